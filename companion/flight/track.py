"""The recent position track of a flight: a ring buffer of position reports with their ENU
coordinates computed once on arrival, searched with numpy.

Its capacity is counted in reports, so how much time it covers depends on the telemetry rate:
65,536 reports hold over a minute even at 1 kHz (a stub at 100x), which is how far the
measurement consumer may lag behind the vehicle without losing where a waypoint was passed.
"""

from __future__ import annotations

import asyncio
import time

import numpy as np

from companion.flight.types import Position

CAPACITY = 65_536
CLIMB_TOLERANCE_M = 0.5
"""A waypoint's position must be this close to its altitude (metres): the survey starts above
home, and the climb enters the first waypoint's acceptance radius below its altitude."""
CLIMB_WAIT_S = 10.0
"""At most this many (wall) seconds are waited for the vehicle to reach that altitude."""


class PositionTrack:
    """Append position reports with their ENU metres; find the one nearest a point."""

    def __init__(self, capacity: int = CAPACITY) -> None:
        self._enu = np.full((capacity, 3), np.nan)
        self._t_mono_s = np.full(capacity, np.nan)
        self._reports: list[Position | None] = [None] * capacity
        self._next = 0
        self._count = 0

    def __len__(self) -> int:
        return self._count

    def append(self, report: Position, enu_m: tuple[float, float, float]) -> None:
        """Add a report and its ENU position (metres); the oldest goes when full."""
        self._enu[self._next] = enu_m
        self._t_mono_s[self._next] = report.t_mono_s
        self._reports[self._next] = report
        self._next = (self._next + 1) % len(self._reports)
        self._count = min(self._count + 1, len(self._reports))

    def nearest(self, point_enu_m: tuple[float, float, float], since_s: float = -np.inf,
                min_up_m: float = -np.inf) -> tuple[Position, tuple[float, float, float]] | None:
        """The report nearest (3D) to ``point_enu_m`` among those received at or after
        ``since_s`` (monotonic seconds) at least ``min_up_m`` up, and its ENU position; None
        if there is none."""
        n = self._count
        enu, t = self._enu[:n], self._t_mono_s[:n]
        gap = np.where((t >= since_s) & (enu[:, 2] >= min_up_m),
                       np.sum((enu - np.asarray(point_enu_m)) ** 2, axis=1), np.inf)
        if not np.isfinite(np.min(gap, initial=np.inf)):
            return None
        i = int(np.argmin(gap))
        report = self._reports[i]
        assert report is not None
        return report, (float(enu[i, 0]), float(enu[i, 1]), float(enu[i, 2]))


async def nearest_at_altitude(track: PositionTrack, point_enu_m: tuple[float, float, float],
                              since_s: float) -> tuple[Position, tuple[float, float, float]] | None:
    """:meth:`PositionTrack.nearest` to ``point_enu_m`` (ENU metres), but once that is below
    the point's altitude by more than ``CLIMB_TOLERANCE_M`` (still climbing), the nearest of
    the reports at the altitude as soon as there is one (waiting up to ``CLIMB_WAIT_S``; then
    the nearest there is)."""
    closest = track.nearest(point_enu_m, since_s)
    floor_m = point_enu_m[2] - CLIMB_TOLERANCE_M
    if closest is None or closest[1][2] >= floor_m:
        return closest
    deadline = time.monotonic() + CLIMB_WAIT_S
    while time.monotonic() < deadline:
        there = track.nearest(point_enu_m, since_s, floor_m)
        if there is not None:
            return there
        await asyncio.sleep(0.02)
    return closest
