"""Shared test set-up.

Ctrl-C reaches every process the tests start as a terminal would give it: a run launched as a
background job of a non-interactive shell (``./.ci/run &`` from a script) starts with SIGINT
ignored, which every child would inherit, so the tests that stop a flight, a stub or a relay
with SIGINT waited for ever. Python's own handler here is reset to the default by each exec.
"""

import signal

if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)
