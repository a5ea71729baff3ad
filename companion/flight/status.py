"""The vehicle's status for the field log: what telemetry last said, logged as a ``vehicle``
record every STATUS_PERIOD_S of vehicle time while positions come.

The position reader and the watchers (companion.flight.watch) update one :class:`LiveStatus`;
:func:`log_status` reads the heading and writes it. The live view and CoT follow the log, so
this is how they learn where the vehicle is between measurements, where it points, its battery
and its link (docs/view.md). A record is written only after a new position: a lost link
repeats no stale position (the ``link_lost`` event says so), and the record after the link
comes back carries ``link: ok``.
"""

from __future__ import annotations

import asyncio
import math
from collections.abc import Awaitable, Callable

from companion.fieldlog import VehicleStatus
from companion.flight.records import utc_now
from companion.flight.types import Position

STATUS_PERIOD_S = 0.5
"""Seconds of vehicle time between two ``vehicle`` records: a live marker moving twice a
second (5 m at 10 m/s), about 3,600 lines in a 30-minute flight."""
MIN_STATUS_PERIOD_S = 0.1
"""Fewest seconds (companion clock) between two records, however fast a simulator runs."""


class LiveStatus:
    """The newest of each telemetry value (position in WGS84 and mission ENU metres)."""

    def __init__(self, time_scale: float = 1.0) -> None:
        self.time_scale = time_scale
        """Vehicle seconds per companion second (a sped-up simulator), for the ground speed."""
        self.position: Position | None = None
        self.enu_m: tuple[float, float, float] | None = None
        self.heading_deg: float | None = None
        self.battery_pct: float | None = None
        self.link_ok = True
        self.flight_mode: str | None = None
        self._fresh = False
        self._last: VehicleStatus | None = None

    def update_position(self, p: Position, enu_m: tuple[float, float, float]) -> None:
        self.position, self.enu_m, self._fresh = p, enu_m, True

    def update_heading(self, heading_deg: float) -> None:
        self.heading_deg = heading_deg % 360.0 if math.isfinite(heading_deg) else None

    def update_battery(self, pct: float) -> None:
        self.battery_pct = pct if math.isfinite(pct) else None

    @property
    def has_new_position(self) -> bool:
        """Whether a position came since the last record."""
        return self._fresh and self.position is not None

    def record(self) -> VehicleStatus | None:
        """The record of the newest position, or None when no position came since the last."""
        if not self._fresh or self.position is None or self.enu_m is None:
            return None
        p, (east, north, up) = self.position, self.enu_m
        speed = None
        last = self._last
        if last is not None and p.t_mono_s > last.t_mono_s:
            speed = (math.hypot(east - last.east_m, north - last.north_m)
                     / ((p.t_mono_s - last.t_mono_s) * self.time_scale))
        self._fresh = False
        self._last = VehicleStatus(
            t_mono_s=p.t_mono_s, t_utc=utc_now(), lat_deg=p.lat_deg, lon_deg=p.lon_deg,
            alt_rel_m=p.alt_rel_m, east_m=east, north_m=north, up_m=up,
            heading_deg=self.heading_deg, ground_speed_m_s=speed, battery_pct=self.battery_pct,
            link="ok" if self.link_ok else "lost", flight_mode=self.flight_mode)
        return self._last


def status_period_s(time_scale: float) -> float:
    """Companion seconds between records: STATUS_PERIOD_S of vehicle time, at least
    MIN_STATUS_PERIOD_S."""
    return max(STATUS_PERIOD_S / time_scale, MIN_STATUS_PERIOD_S)


async def log_status(status: LiveStatus, write: Callable[[VehicleStatus], None],
                     heading_deg: Callable[[], Awaitable[float]] | None = None) -> None:
    """Write the status every :func:`status_period_s` when a position came since, with the
    heading ``heading_deg`` reads just before (degrees from north; None: none); until
    cancelled."""
    period_s = status_period_s(status.time_scale)
    while True:
        await asyncio.sleep(period_s)
        if heading_deg is not None and status.has_new_position:
            status.update_heading(await heading_deg())
        record = status.record()
        if record is not None:
            write(record)
