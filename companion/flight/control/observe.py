"""Observe control: the companion never commands the vehicle; the pilot flies, and a waypoint
is measured whenever the vehicle comes within the acceptance radius of it."""

from __future__ import annotations

import math
from collections.abc import Coroutine
from typing import Any, ClassVar

from companion.flight.control.base import Arrival, ControlMode


class ObserveControl(ControlMode):
    """No upload, no command, no return to launch: arrivals in the pilot's order."""

    can_replan: ClassVar[bool] = False

    def tasks(self) -> list[Coroutine[Any, Any, None]]:
        """The observer."""
        return [self.observe()]

    async def observe(self) -> None:
        """Observe control: an arrival whenever the vehicle is within the acceptance radius of a
        waypoint not yet measured (the pilot chooses the order; the plan never changes)."""
        seg = self.plan.segment
        pending = set(range(len(seg)))
        radius = self.flight.acceptance_radius_m
        async for p in self.vehicle.positions():
            here = self.flown(p)
            near = [i for i in pending if math.dist(here, tuple(seg.enu_m[i])) <= radius]
            for position in sorted(near):
                pending.discard(position)
                await self.arrivals.put(Arrival(segment=seg, position=position))
            if not pending:
                return

    async def finish(self) -> None:
        """Nothing: the pilot flies; we never command."""
