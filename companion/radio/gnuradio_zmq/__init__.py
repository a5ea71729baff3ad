"""The ``zmq`` radio driver: readings from a GNU Radio flowgraph's ZMQ PUB Sink.

``driver`` holds the two drivers (raw IQ, a power stream) and their options; ``subscriber``
the SUB socket, drained by a thread that stamps each message on arrival; ``wire`` what the
sink sends (its message frames and tag header).
"""
