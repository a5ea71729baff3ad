"""Run ``sitl_stub`` as a child process for ``companion fly --sitl-stub``.

The stub sends to a free UDP port on 127.0.0.1 where MAVSDK listens (``udpin``). It is a
separate process, not an import: the companion and the vehicle meet only over MAVLink. It runs
in a process group of its own, so a Ctrl-C at the terminal reaches the companion only, which
stops the stub after the flight has logged its end; it is stopped with SIGTERM, which ends it
silently while it is still starting (a SIGINT then would interrupt its imports and print
Python's fatal-error traceback) and cleanly once it runs.
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
from types import TracebackType

STOP_TIMEOUT_S = 5.0
MIN_SPEEDUP, MAX_SPEEDUP = 1.0, 100.0
"""The range of ``sitl-stub --speedup`` (its clock refuses others)."""
DEFAULT_SPEEDUP = 20.0
SPEEDUP_CAP_ENV = "SITL_STUB_MAX_SPEEDUP"
"""When set, the stub runs no faster than this (sitl_stub/clock.py; ``.ci/run``'s loaded run):
:func:`stub_speedup` applies the same cap, so the companion's time scale is the stub's."""


def stub_speedup(speedup: float) -> float:
    """The speedup the stub will run at: ``speedup``, or ``$SITL_STUB_MAX_SPEEDUP`` if lower."""
    cap = os.environ.get(SPEEDUP_CAP_ENV)
    return speedup if cap is None else min(speedup, max(float(cap), MIN_SPEEDUP))


def free_udp_port() -> int:
    """A UDP port on 127.0.0.1 that nothing is bound to right now."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


class StubProcess:
    """``with StubProcess(lat, lon, alt) as stub:`` runs a PX4-flavoured stub; ``stub.url``."""

    def __init__(self, lat_deg: float, lon_deg: float, alt_m: float, *, speedup: float = 20.0,
                 autopilot: str = "px4", extra_args: tuple[str, ...] = ()) -> None:
        self.port = free_udp_port()
        self.url = f"udpin://127.0.0.1:{self.port}"
        self._args = [sys.executable, "-m", "sitl_stub", "--autopilot", autopilot,
                      "--connect", f"udpout:127.0.0.1:{self.port}",
                      "--home", f"{lat_deg},{lon_deg},{alt_m}", "--speedup", f"{speedup:g}",
                      "--log-level", "WARNING", *extra_args]
        self._proc: subprocess.Popen[bytes] | None = None

    def __enter__(self) -> StubProcess:
        self._proc = subprocess.Popen(self._args, stdin=subprocess.DEVNULL, process_group=0)
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        proc = self._proc
        if proc is None or proc.poll() is not None:
            return
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(timeout=STOP_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
