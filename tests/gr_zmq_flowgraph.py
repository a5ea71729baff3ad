"""A headless GNU Radio flowgraph for tests/unit/test_zmq_driver.py, run until SIGTERM.

A tone (``--amplitude`` at ``--tone-hz``) plus complex Gaussian noise of total power
``--noise-power`` (full-scale units), throttled to ``--sample-rate``, into a ZMQ PUB Sink at
``--address``: as raw IQ (``--format complex64``), or as |x|^2 in dB per item (``float32``).
``--tag-every N`` adds an ``rx_time`` tag (a tuple of uint64 and double, as UHD sends) every N
items, and ``--pass-tags`` has the sink send tags. It runs with the interpreter GNU Radio's
Python bindings are built for (Debian's: /usr/bin/python3), not the project's.
"""

from __future__ import annotations

import argparse
import math
import signal

import pmt
from gnuradio import analog, blocks, gr, zeromq


def flowgraph(args: argparse.Namespace) -> gr.top_block:
    """The flowgraph the arguments describe (not started)."""
    tb = gr.top_block("zmq test source")
    tone = analog.sig_source_c(args.sample_rate, analog.GR_COS_WAVE, args.tone_hz,
                               args.amplitude)
    # GR_GAUSSIAN complex noise of amplitude a has a total power of a^2 (Debian's 3.10.5: I
    # and Q of variance a^2 / 2 each, measured)
    noise = analog.noise_source_c(analog.GR_GAUSSIAN, math.sqrt(args.noise_power), 1)
    add = blocks.add_cc()
    tb.connect(tone, (add, 0))
    tb.connect(noise, (add, 1))
    if args.tag_every:
        rx_time = pmt.make_tuple(pmt.from_uint64(1_700_000_000), pmt.from_double(0.25))
        strobe = blocks.tags_strobe(gr.sizeof_gr_complex, rx_time, args.tag_every,
                                    pmt.intern("rx_time"))
        tb.connect(strobe, (add, 2))  # zeros: only its tags reach the sum
    throttle = blocks.throttle(gr.sizeof_gr_complex, args.sample_rate)
    tb.connect(add, throttle)
    if args.format == "complex64":
        sink = zeromq.pub_sink(gr.sizeof_gr_complex, 1, args.address, 100, args.pass_tags, -1,
                               args.key)
        tb.connect(throttle, sink)
    else:
        sink = zeromq.pub_sink(gr.sizeof_float, 1, args.address, 100, args.pass_tags, -1,
                               args.key)
        tb.connect(throttle, blocks.complex_to_mag_squared(), blocks.nlog10_ff(10.0), sink)
    return tb


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--address", required=True)
    parser.add_argument("--format", choices=("complex64", "float32"), default="complex64")
    parser.add_argument("--sample-rate", type=float, default=256e3)
    parser.add_argument("--tone-hz", type=float, default=40e3)
    parser.add_argument("--amplitude", type=float, default=0.1)
    parser.add_argument("--noise-power", type=float, default=1e-4)
    parser.add_argument("--tag-every", type=int, default=0)
    parser.add_argument("--pass-tags", action="store_true")
    parser.add_argument("--key", default="")
    tb = flowgraph(parser.parse_args())
    stop = {signal.SIGTERM, signal.SIGINT}
    signal.pthread_sigmask(signal.SIG_BLOCK, stop)  # before start: GNU Radio's threads inherit it
    tb.start()
    print("running", flush=True)
    signal.sigwait(stop)
    tb.stop()
    tb.wait()


if __name__ == "__main__":
    main()
