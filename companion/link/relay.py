"""The signing relay: MAVSDK cannot sign MAVLink 2, so it talks to this relay on loopback and
the relay talks to the vehicle, signing every frame it forwards there and checking every frame
that comes back (docs/security.md, "The relay").

::

    MAVSDK (udpout://127.0.0.1:G) <-- loopback UDP --> relay <-- vehicle URL --> autopilot
                                   unsigned          signs / checks         signed

Towards the vehicle each frame from MAVSDK is re-framed as signed MAVLink 2 (its system,
component and sequence kept, the CRC recomputed, link id and a strictly increasing wall-clock
timestamp appended). MAVSDK sends first (its heartbeat), so a vehicle that answers only whoever
spoke to it (``udpin``) is reached too. The first sender on the loopback port G is taken to be
MAVSDK and is the only one the relay forwards for from then on: whatever it accepts there goes
out signed. From the vehicle a signed frame must verify with the key and
be newer on its stream (companion.link.signing.Verifier) or it is dropped; an unsigned one is
dropped when ``require_signed`` (but RADIO_STATUS and RADIO, which telemetry radios inject
unsigned, as ArduPilot accepts them), else forwarded. Accepted frames go to MAVSDK byte for
byte. Every drop is counted; the first of each (reason, source, message) is reported at once
and the rest in sums every REPORT_INTERVAL_S, as ``link_rejected`` records.

It runs as its own process (``python -m companion.link.relay``, started by
companion.link.process), blocking in ``select`` on two file descriptors: the companion's
estimators, event loop and GIL cannot delay it, and it holds no state the flight needs but the
key. It writes one JSON object a line on stdout: ``ready`` once its sockets are open,
``link_rejected`` as above, ``stopped`` with its counters at the end.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import select
import signal
import socket
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from companion.errors import CompanionError
from companion.link.key_file import read_key_file
from companion.link.signing import SigningClock, Verifier, sign_frame
from companion.link.transport import LinkUrl, Peer, Transport, open_transport

REPORT_INTERVAL_S = 1.0
MAX_REPORT_KEYS = 256
"""Distinct (reason, source, message) keys reported one by one; past them a flood of new ones
(say unsigned frames from every system id) is summed per reason under OTHER_*."""
OTHER_SOURCE, OTHER_MESSAGE = -1, "*"
SELECT_TIMEOUT_S = 0.25
ACCEPT_UNSIGNED = frozenset({mavlink.MAVLINK_MSG_ID_RADIO_STATUS, mavlink.MAVLINK_MSG_ID_RADIO})


def parse_datagram(data: bytes) -> list[mavlink.MAVLink_message]:
    """The frames of one UDP datagram, parsed on their own: a datagram carries whole frames,
    so a truncated one is dropped with it instead of swallowing the start of the next datagram
    (as one parser across datagrams would)."""
    parser = mavlink.MAVLink(None)
    parser.robust_parsing = True
    return parser.parse_buffer(data) or []


@dataclass
class RelayStats:
    """Frames through the relay (mutable, owned by it)."""

    to_vehicle: int = 0
    from_vehicle: int = 0
    unsignable: int = 0
    """Frames from MAVSDK of a message the dialect does not know (not forwarded)."""
    foreign: int = 0
    """Datagrams on the loopback side from anyone but MAVSDK (not forwarded)."""
    bad_frames: int = 0
    rejected: dict[str, int] = field(default_factory=dict)


class RejectionReport:
    """Turns drops into ``link_rejected`` records: the first of each (reason, source, message)
    at once, the rest summed per key every ``interval_s`` (seconds of ``clock``). Past
    ``max_keys`` distinct keys, new ones count under (reason, OTHER_SOURCE, OTHER_SOURCE,
    OTHER_MESSAGE), so neither the relay's memory nor the records grow with a flood."""

    def __init__(self, emit: Callable[[dict[str, Any]], None],
                 interval_s: float = REPORT_INTERVAL_S,
                 clock: Callable[[], float] = time.monotonic,
                 max_keys: int = MAX_REPORT_KEYS) -> None:
        self._emit, self._interval_s, self._clock = emit, interval_s, clock
        self._max_keys = max_keys
        self._seen: set[tuple[str, int, int, str]] = set()
        self._pending: dict[tuple[str, int, int, str], int] = {}
        self._flushed_s = clock()
        self.total = 0

    def add(self, reason: str, src_system: int, src_component: int, message: str) -> None:
        """One dropped frame."""
        self.total += 1
        key = (reason, src_system, src_component, message)
        if key not in self._seen and len(self._seen) >= self._max_keys:
            key = (reason, OTHER_SOURCE, OTHER_SOURCE, OTHER_MESSAGE)
        if key not in self._seen:
            self._seen.add(key)
            self._send(key, 1)
        else:
            self._pending[key] = self._pending.get(key, 0) + 1
        self.flush_due()

    def flush_due(self, force: bool = False) -> None:
        """Emit the sums if ``interval_s`` has passed since the last (or ``force``)."""
        if self._pending and (force or self._clock() - self._flushed_s >= self._interval_s):
            for key, count in self._pending.items():
                self._send(key, count)
            self._pending.clear()
            self._flushed_s = self._clock()

    def _send(self, key: tuple[str, int, int, str], count: int) -> None:
        reason, system, component, message = key
        self._emit({"kind": "link_rejected", "reason": reason, "src_system": system,
                    "src_component": component, "message": message, "count": count,
                    "total": self.total})


class Relay:
    """Forwards between MAVSDK on loopback (``gcs_port`` on 127.0.0.1, 0 for any free one;
    ``self.gcs_port`` is the one bound) and ``vehicle``; see the module.

    ``key`` is the 32-byte secret, ``link_id`` (0-255) the one stamped on signed frames."""

    def __init__(self, *, vehicle: Transport, key: bytes, link_id: int, require_signed: bool,
                 emit: Callable[[dict[str, Any]], None], gcs_port: int = 0) -> None:
        self.vehicle = vehicle
        self.gcs = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.gcs.bind(("127.0.0.1", gcs_port))
        self.gcs_port = int(self.gcs.getsockname()[1])
        self._gcs_peer: tuple[str, int] | None = None
        self._key, self._link_id, self._require_signed = key, link_id, require_signed
        self.clock = SigningClock()
        self.verifier = Verifier(key, self.clock)
        self.stats = RelayStats()
        self.report = RejectionReport(emit)
        self._from_vehicle = mavlink.MAVLink(None)
        self._from_vehicle.robust_parsing = True

    def run(self, running: Callable[[], bool]) -> None:
        """Relay until ``running()`` is False (checked at least every SELECT_TIMEOUT_S) or the
        vehicle's end closes."""
        gcs, vehicle = self.gcs.fileno(), self.vehicle.fileno()
        while running():
            try:
                readable, _, _ = select.select([gcs, vehicle], [], [], SELECT_TIMEOUT_S)
            except InterruptedError:
                continue
            for fd in readable:
                if fd == gcs:
                    data, peer = self.gcs.recvfrom(65_535)
                    self.from_gcs(data, peer)
                else:
                    data, peer = self.vehicle.receive()
                    if not data:
                        return
                    self.from_vehicle(data, peer)
            self.report.flush_due()
        self.report.flush_due(force=True)

    def from_gcs(self, data: bytes, peer: tuple[str, int]) -> None:
        """MAVSDK's datagram: each frame signed and sent to the vehicle (one write)."""
        if self._gcs_peer is None and peer[0] == "127.0.0.1":
            self._gcs_peer = peer
        if peer != self._gcs_peer:
            self.stats.foreign += 1
            return
        out = bytearray()
        for msg in parse_datagram(data):
            if isinstance(msg, mavlink.MAVLink_bad_data):
                self.stats.bad_frames += 1
                continue
            signed = sign_frame(bytes(msg.get_msgbuf()), self._key, self._link_id,
                                self.clock.next())
            if signed is None:
                self.stats.unsignable += 1
                continue
            out += signed
            self.stats.to_vehicle += 1
        if out:
            self.vehicle.send(bytes(out))

    def from_vehicle(self, data: bytes, peer: Peer) -> None:
        """The vehicle's bytes: accepted frames to MAVSDK (one datagram), drops reported. A UDP
        datagram (``peer`` given) is parsed on its own; a stream (TCP, serial) goes on."""
        out = bytearray()
        msgs = (parse_datagram(data) if peer is not None
                else self._from_vehicle.parse_buffer(data) or [])
        for msg in msgs:
            if isinstance(msg, mavlink.MAVLink_bad_data):
                self.stats.bad_frames += 1
                continue
            frame = bytes(msg.get_msgbuf())
            verdict = self.verifier.check(frame)
            if verdict == "unsigned" and (not self._require_signed
                                          or msg.get_msgId() in ACCEPT_UNSIGNED):
                verdict = "ok"
            if verdict != "ok":
                rejected = self.stats.rejected
                rejected[verdict] = rejected.get(verdict, 0) + 1
                self.report.add(verdict, msg.get_srcSystem(), msg.get_srcComponent(),
                                msg.get_type())
                continue
            out += frame
            self.stats.from_vehicle += 1
        if out:
            self.vehicle.accepted(peer)
            if self._gcs_peer is None:
                return  # MAVSDK has not spoken yet
            with contextlib.suppress(OSError):  # MAVSDK gone
                self.gcs.sendto(bytes(out), self._gcs_peer)

    def close(self) -> None:
        """Close both ends."""
        self.gcs.close()
        self.vehicle.close()


def _emitter() -> Callable[[dict[str, Any]], None]:
    """Writes one JSON line on stdout without ever blocking the relay: stdout is made
    non-blocking and a line the pipe has no room for is dropped (lines are shorter than
    PIPE_BUF, so each write is whole or nothing)."""
    fd = sys.stdout.fileno()
    os.set_blocking(fd, False)

    def emit(record: dict[str, Any]) -> None:
        with contextlib.suppress(BlockingIOError):
            os.write(fd, (json.dumps(record, separators=(",", ":")) + "\n").encode())

    return emit


def build_parser() -> argparse.ArgumentParser:
    """The relay process's arguments (given by companion.link.process)."""
    p = argparse.ArgumentParser(prog="python -m companion.link.relay",
                                description="MAVLink 2 signing relay between MAVSDK and a vehicle")
    p.add_argument("--vehicle", required=True, help="vehicle URL, e.g. udpin://0.0.0.0:14550")
    p.add_argument("--gcs-port", type=int, default=0,
                   help="the UDP port on 127.0.0.1 MAVSDK sends to (default: any free one)")
    p.add_argument("--key-file", required=True, help="32-byte signing key file (mode 0600)")
    p.add_argument("--link-id", type=int, default=0, help="link id of signed frames (0-255)")
    p.add_argument("--require-signed", action="store_true",
                   help="drop unsigned frames from the vehicle")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Run the relay until SIGINT or SIGTERM; returns the exit code."""
    args = build_parser().parse_args(argv)
    emit = _emitter()
    try:
        key = read_key_file(args.key_file)
        vehicle = open_transport(LinkUrl.parse(args.vehicle))
    except CompanionError as e:
        emit({"kind": "error", "error": f"{type(e).__name__}: {e}"})
        return 2
    relay = Relay(vehicle=vehicle, gcs_port=args.gcs_port, key=key, link_id=args.link_id,
                  require_signed=args.require_signed, emit=emit)
    stop: list[int] = []
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda signum, _frame: stop.append(signum))
    emit({"kind": "ready", "gcs_side_port": relay.gcs_port,
          "vehicle_side_port": getattr(vehicle, "local_port", None)})
    try:
        relay.run(lambda: not stop)
    finally:
        emit({"kind": "stopped", **asdict(relay.stats)})
        relay.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
