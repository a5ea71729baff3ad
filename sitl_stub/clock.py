"""Simulated time: the vehicle's clock runs ``speedup`` times faster than the wall clock.

Everything the vehicle does (physics, telemetry rates, failsafe timers, MAVLink timestamps) runs
on simulated time; only link-level protocol timeouts (mission re-requests) use the wall clock,
because they concern the real UDP link.
"""

from __future__ import annotations

import logging
import os
import time
from collections.abc import Callable

MIN_SPEEDUP = 1.0
MAX_SPEEDUP = 100.0
CAP_ENV = "SITL_STUB_MAX_SPEEDUP"
"""Environment variable: when set, no stub runs faster than this (a loaded machine: at 50x a
10 ms scheduling delay is 5 m of flight at 10 m/s, more than a waypoint's acceptance radius;
``.ci/run`` sets 20 for its loaded run). The companion's ``StubProcess`` reads it too, so its
time scale is the stub's."""

log = logging.getLogger(__name__)


def capped_speedup(speedup: float) -> float:
    """``speedup`` no faster than ``$SITL_STUB_MAX_SPEEDUP`` (when set)."""
    cap = os.environ.get(CAP_ENV)
    if cap is None or speedup <= float(cap):
        return speedup
    log.warning("speedup %g capped to %s by %s", speedup, cap, CAP_ENV)
    return max(float(cap), MIN_SPEEDUP)


class SimClock:
    """Maps wall time to simulated time since boot.

    Parameters
    ----------
    speedup:
        Simulated seconds per wall second, 1 to 100.
    wall_s:
        Monotonic wall clock in seconds (injectable for tests).
    unix_s:
        Unix epoch clock in seconds, sampled once at boot to anchor ``time_unix_usec``.
    """

    def __init__(
        self,
        speedup: float,
        wall_s: Callable[[], float] = time.monotonic,
        unix_s: Callable[[], float] = time.time,
    ) -> None:
        if not MIN_SPEEDUP <= speedup <= MAX_SPEEDUP:
            raise ValueError(f"speedup must be in [{MIN_SPEEDUP}, {MAX_SPEEDUP}], got {speedup}")
        self.speedup = capped_speedup(speedup)
        self._wall_s = wall_s
        self._wall0_s = wall_s()
        self._unix0_s = unix_s()

    def reset(self) -> None:
        """Restart simulated time at 0 (the vehicle boots now)."""
        self._wall0_s = self._wall_s()

    def t_sim_s(self) -> float:
        """Simulated seconds since boot."""
        return (self._wall_s() - self._wall0_s) * self.speedup

    @staticmethod
    def time_boot_ms(t_sim_s: float) -> int:
        """MAVLink ``time_boot_ms`` (uint32, wraps) for simulated time ``t_sim_s``."""
        return int(t_sim_s * 1000.0) & 0xFFFFFFFF

    def time_unix_usec(self, t_sim_s: float) -> int:
        """MAVLink ``time_usec`` as Unix epoch microseconds at simulated time ``t_sim_s``."""
        return int((self._unix0_s + t_sim_s) * 1e6)
