"""The recent position track of a flight: a ring buffer of position reports with their ENU
coordinates computed once on arrival, searched with numpy.

Waypoints are matched in the frame they are flown in (east and north about the origin, up as
the autopilot's height above home: :func:`~companion.flight.waypoints.flown_position_m`); the
measurement is placed at the closest approach: the nearest report, or the point between it and
the report before or after it nearest the waypoint when the two are at most ``MAX_CHORD_M``
apart, so a report dropped on a loaded link (MAVSDK drops callbacks a slow subscriber misses)
does not move a pass metres from where it was.

Its capacity is counted in reports, so how much time it covers depends on the telemetry rate:
65,536 reports hold over a minute even at 1 kHz (a stub at 100x), which is how far the
measurement consumer may lag behind the vehicle without losing where a waypoint was passed.
"""

from __future__ import annotations

import asyncio
import time
from dataclasses import dataclass

import numpy as np

from companion.flight.types import Position
from companion.flight.waypoints import flown_position_m

CAPACITY = 65_536
ALTITUDE_TOLERANCE_M = 3.0
"""A waypoint's position is one at most this far (metres) below its altitude above home, as
the autopilot reports that height: the survey starts above home, and the climb passes under
the first waypoint. Wider than the autopilots' own altitude acceptance (PX4 NAV_MC_ALT_RAD
0.8 m, ArduCopter's WPNAV_RADIUS 2 m, judged in 3-D) and than their cruise error (real PX4
cruises 0.3-0.6 m low, docs/sitl_stub.md), so a sub-metre altitude error never drops a pass."""
MAX_CHORD_M = 10.0
"""Two consecutive reports at most this far apart (metres) are joined by a straight line for
the closest approach: 1 s of a 10 m/s survey, where a fly-through turn bows less than a metre
from the chord; reports farther apart (an outage) are not."""
CLIMB_WAIT_S = 10.0
"""At most this many (wall) seconds are waited for the vehicle to climb to that altitude."""


@dataclass(frozen=True)
class Nearest:
    """The closest approach to a waypoint: the position there (a report, or interpolated
    between two consecutive ones), its ENU position (metres) and its distance from the
    waypoint in the flown frame (metres)."""

    report: Position
    enu_m: tuple[float, float, float]
    distance_m: float


class PositionTrack:
    """Append position reports with their ENU metres; find the one nearest a waypoint."""

    def __init__(self, capacity: int = CAPACITY) -> None:
        self._enu = np.full((capacity, 3), np.nan)
        self._flown = np.full((capacity, 3), np.nan)
        self._t_mono_s = np.full(capacity, np.nan)
        self._reports: list[Position | None] = [None] * capacity
        self._next = 0
        self._count = 0

    def __len__(self) -> int:
        return self._count

    def append(self, report: Position, enu_m: tuple[float, float, float]) -> None:
        """Add a report and its ENU position (metres); the oldest goes when full."""
        self._enu[self._next] = enu_m
        self._flown[self._next] = flown_position_m(enu_m, report)
        self._t_mono_s[self._next] = report.t_mono_s
        self._reports[self._next] = report
        self._next = (self._next + 1) % len(self._reports)
        self._count = min(self._count + 1, len(self._reports))

    def nearest(self, waypoint_m: tuple[float, float, float], since_s: float = -np.inf,
                min_up_m: float = -np.inf) -> Nearest | None:
        """The closest approach (3-D, in the flown frame) to ``waypoint_m`` (east, north metres
        about the origin, up metres above home) among the reports received at or after
        ``since_s`` (monotonic seconds) at least ``min_up_m`` above home: the nearest report,
        or the nearest point of the line from it to its neighbour in time when both qualify and
        are at most ``MAX_CHORD_M`` apart; None if no report does."""
        n = self._count
        flown, t = self._flown[:n], self._t_mono_s[:n]
        ok = (t >= since_s) & (flown[:, 2] >= min_up_m)
        w = np.asarray(waypoint_m)
        gap = np.where(ok, np.sum((flown - w) ** 2, axis=1), np.inf)
        if not np.isfinite(np.min(gap, initial=np.inf)):
            return None
        i = int(np.argmin(gap))
        best = (float(np.sqrt(gap[i])), i, i, 0.0)
        for j in self._neighbours(i):
            if not ok[j]:
                continue
            step = flown[j] - flown[i]
            length2 = float(step @ step)
            if length2 == 0.0 or length2 > MAX_CHORD_M**2:
                continue
            s = min(max(float((w - flown[i]) @ step) / length2, 0.0), 1.0)
            d = float(np.linalg.norm(flown[i] + s * step - w))
            if d < best[0]:
                best = (d, i, j, s)
        d, a, b, s = best
        e, n_, u = (float(v) for v in self._enu[a] + s * (self._enu[b] - self._enu[a]))
        return Nearest(self._between(a, b, s), (e, n_, u), d)

    def _neighbours(self, i: int) -> list[int]:
        """The slots of the reports just before and just after slot ``i`` in time."""
        cap, n = len(self._reports), self._count
        oldest = self._next if n == cap else 0
        newest = (self._next - 1) % cap
        return ([(i - 1) % cap] if i != oldest else []) + ([(i + 1) % cap] if i != newest else [])

    def _between(self, a: int, b: int, s: float) -> Position:
        """The position a fraction ``s`` of the way from slot ``a``'s report to slot ``b``'s
        (WGS84 degrees, altitudes and time linearly interpolated)."""
        ra, rb = self._reports[a], self._reports[b]
        assert ra is not None
        assert rb is not None
        if s == 0.0:
            return ra
        return Position(
            lat_deg=ra.lat_deg + s * (rb.lat_deg - ra.lat_deg),
            lon_deg=ra.lon_deg + s * (rb.lon_deg - ra.lon_deg),
            alt_amsl_m=ra.alt_amsl_m + s * (rb.alt_amsl_m - ra.alt_amsl_m),
            alt_rel_m=ra.alt_rel_m + s * (rb.alt_rel_m - ra.alt_rel_m),
            t_mono_s=ra.t_mono_s + s * (rb.t_mono_s - ra.t_mono_s))


async def nearest_at_altitude(track: PositionTrack, waypoint_m: tuple[float, float, float],
                              since_s: float) -> Nearest | None:
    """:meth:`PositionTrack.nearest` to ``waypoint_m`` among the reports at most
    ``ALTITUDE_TOLERANCE_M`` below its altitude above home. While there is none (still
    climbing), up to ``CLIMB_WAIT_S`` is waited for one; then the nearest there is at any
    height. None: no report since ``since_s``."""
    closest = track.nearest(waypoint_m, since_s)
    if closest is None:
        return None
    floor_m = waypoint_m[2] - ALTITUDE_TOLERANCE_M
    deadline = time.monotonic() + CLIMB_WAIT_S
    while True:
        there = track.nearest(waypoint_m, since_s, floor_m)
        if there is not None:
            return there
        if time.monotonic() >= deadline:
            return track.nearest(waypoint_m, since_s)
        await asyncio.sleep(0.02)
