"""What the control modes share: the arrivals they announce and what they work with.

An arrival is a waypoint of the current segment (:class:`~companion.flight.search.Segment`) the
vehicle has reached. A control mode starts the survey, runs the tasks that notice arrivals (and
fly, where the mode commands the vehicle), takes up a new segment of an active search and ends
the flight. Positions are ENU metres about the mission origin.
"""

from __future__ import annotations

import abc
from collections.abc import Coroutine
from dataclasses import dataclass
from typing import Any, ClassVar, Protocol

from companion.config import Flight
from companion.flight.search import SearchPlan, Segment
from companion.flight.types import EventLog, Home, Position, Waypoint
from companion.flight.vehicle import MavsdkVehicle
from companion.flight.waypoints import flown_position_m, position_enu_m
from companion.geo import GeoOrigin


@dataclass(frozen=True, kw_only=True)
class Arrival:
    """Waypoint ``position`` (an index into ``segment``) reached."""

    segment: Segment
    position: int


class ArrivalQueue(Protocol):
    """Where arrivals go: an ``asyncio.Queue`` of them (or of them and other work)."""

    async def put(self, item: Arrival, /) -> None: ...


class ControlMode(abc.ABC):
    """One way of flying the survey. ``flight`` is the mission's flight section (altitude above
    home and acceptance radius in metres, speed in m/s); arrivals go to ``arrivals``."""

    can_replan: ClassVar[bool] = True
    """Whether the mode can fly a segment other than the survey (active search)."""

    def __init__(self, *, vehicle: MavsdkVehicle, plan: SearchPlan, flight: Flight,
                 origin: GeoOrigin, home: Home, arrivals: ArrivalQueue,
                 event: EventLog) -> None:
        self.vehicle, self.plan, self.flight = vehicle, plan, flight
        self.origin, self.home = origin, home
        self.arrivals, self.event = arrivals, event

    def flown(self, p: Position) -> tuple[float, float, float]:
        """A position report in the frame waypoints are flown in (east and north metres about
        the origin, up the autopilot's height above home), where arrivals are judged."""
        return flown_position_m(position_enu_m(p, self.origin, self.home), p)

    async def start(self, waypoints: list[Waypoint]) -> None:  # noqa: B027  (a default: none)
        """Before the TaskGroup: nothing to do unless the mode needs the survey on board."""

    @abc.abstractmethod
    def tasks(self) -> list[Coroutine[Any, Any, None]]:
        """The coroutines the flight's TaskGroup runs until the last measurement."""

    async def take_up(self, segment: Segment) -> None:  # noqa: B027  (a default: none)
        """``segment`` has just replaced the plan's: nothing to do unless the mode must tell
        the vehicle (the tasks follow ``plan.segment``)."""

    async def finish(self) -> None:
        """After the last measurement: return to launch."""
        await self.vehicle.return_to_launch()
        self.event("return_to_launch")

    async def _announce_up_to(self, seg: Segment, reached: int) -> None:
        """Queue arrivals for every waypoint of ``seg`` below ``reached`` not announced yet."""
        while seg.announced < min(reached, len(seg)):
            await self.arrivals.put(Arrival(segment=seg, position=seg.announced))
            seg.announced += 1
