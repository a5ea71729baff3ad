"""Guided control: the survey flown as goto commands, for testbeds that allow only GUIDED and
LAND. A new segment of an active search is taken up by the goto loop at once."""

from __future__ import annotations

import math
from collections.abc import Coroutine
from typing import Any

from companion.flight.control.base import ControlMode
from companion.flight.search import Segment
from companion.flight.waypoints import to_waypoints


class GuidedControl(ControlMode):
    """Take off, then a goto per waypoint; an arrival each time one is reached."""

    def tasks(self) -> list[Coroutine[Any, Any, None]]:
        """The goto loop."""
        return [self.fly_guided()]

    async def fly_guided(self) -> None:
        """Guided control: a goto per waypoint of the segment, the next once the vehicle is
        within the acceptance radius of the current one; a new segment is taken up at once."""
        await self.vehicle.take_off(self.flight.altitude_m)
        self.event("took_off", alt_rel_m=self.flight.altitude_m)
        while True:
            seg = self.plan.segment
            waypoints = to_waypoints(seg.enu_m, self.origin, self.flight.altitude_m)
            for position in range(seg.announced, len(seg)):
                await self.vehicle.goto(waypoints[position], self.home)
                if not await self._until_within(seg, position):
                    break  # replaced
                await self._announce_up_to(seg, position + 1)
            else:
                await self._until_within(seg, None)  # hold until a new segment

    async def _until_within(self, seg: Segment, position: int | None) -> bool:
        """Wait for the vehicle within the acceptance radius of waypoint ``position`` of
        ``seg`` (True), or for ``seg`` to be replaced (False); None waits only for that."""
        radius = self.flight.acceptance_radius_m
        async for p in self.vehicle.positions():
            if self.plan.segment is not seg:
                return False
            if position is not None and math.dist(
                    self.flown(p), tuple(seg.enu_m[position])) <= radius:
                return True
        return False
