"""Mission control: the survey is uploaded and the autopilot flies it.

Arrivals come from the mission progress, and from the position track where progress messages
are lost. The mission's end (progress at its total, or the vehicle in HOLD with the mission
finished or at its last item: PX4 switches to HOLD when it is done) ends the
segment at once: every waypoint not yet announced is announced, to be measured from the track
or logged missed. A new segment of an active search is uploaded mid-flight.
"""

from __future__ import annotations

import math
import time
from collections.abc import Coroutine
from typing import Any

from companion.flight.control.base import ControlMode
from companion.flight.search import Segment
from companion.flight.types import Waypoint
from companion.flight.waypoints import to_waypoints


class MissionControl(ControlMode):
    """Upload, arm and start the survey; arrivals from progress and positions."""

    async def start(self, waypoints: list[Waypoint]) -> None:
        """Upload the survey, arm and start it."""
        await self.vehicle.upload(waypoints, self.home, self.flight.speed_m_s,
                                  self.flight.acceptance_radius_m)
        self.event("uploaded", waypoints=len(waypoints))
        await self.vehicle.arm_and_start()
        self.plan.segment.started = True
        self.event("mission_started")

    def tasks(self) -> list[Coroutine[Any, Any, None]]:
        """The progress reader, the position-track fallback and the hold watcher."""
        return [self.read_progress(), self.arrivals_by_position(), self.end_on_hold()]

    async def take_up(self, segment: Segment) -> None:
        """Upload ``segment`` mid-flight and start it (an empty one: nothing to fly)."""
        if not len(segment):
            return
        flight = self.flight
        await self.vehicle.replace_mission(
            to_waypoints(segment.enu_m, self.origin, flight.altitude_m), self.home,
            flight.speed_m_s, flight.acceptance_radius_m)
        segment.started = True
        self.event("uploaded", waypoints=len(segment),
                   first_waypoint_index=segment.indices[0])
        self.event("mission_started")

    async def read_progress(self) -> None:
        """Turn mission progress into one arrival per waypoint of the segment passed. After a
        mid-flight upload, progress counts only once it reports the new mission from its start
        (a report of the replaced mission still in flight would announce the new one done)."""
        async for state in self.vehicle.mission_states():
            seg = self.plan.segment
            if not seg.synced:
                if state.reached != 0 or state.total != len(seg):
                    continue
                seg.synced = True
            if state.reached - seg.announced > 1:
                self.event("progress_jump", from_reached=seg.announced,
                           to_reached=state.reached)
            await self._announce_up_to(seg, state.reached)
            if state.total and state.reached >= state.total:
                await self._end(seg, "progress")

    async def end_on_hold(self) -> None:
        """End the segment when the vehicle reports HOLD (every heartbeat) with its mission
        finished or at its last item: progress reports lost on the way (MAVSDK sends one per
        change, and drops callbacks when starved) must not leave the flight waiting. Only once
        the segment's mission was started: a mid-flight upload holds the vehicle while MAVSDK
        may still call the replaced mission finished (under load, real PX4 ended a new
        82-waypoint pattern so before it was started, and every one of them was missed)."""
        async for mode in self.vehicle.flight_modes():
            if mode == "HOLD" and await self.vehicle.mission_over():
                seg = self.plan.segment
                if seg.synced and seg.started:
                    await self._end(seg, "hold")

    async def _end(self, seg: Segment, source: str) -> None:
        """The autopilot has finished ``seg``: log it and announce every waypoint left."""
        if seg.ended_s is not None:
            return
        seg.ended_s = time.monotonic()
        self.event("mission_ended", source=source, announced=seg.announced,
                   waypoints=len(seg))
        await self._announce_up_to(seg, len(seg))

    async def arrivals_by_position(self) -> None:
        """The same arrivals from the position track, for when progress messages are lost:
        within the acceptance radius of a waypoint not yet announced, every waypoint up to it
        has been passed (the mission flies them in order)."""
        radius = self.flight.acceptance_radius_m
        lookahead = 3
        async for p in self.vehicle.positions():
            seg = self.plan.segment
            if p.t_mono_s < seg.since_s:
                continue
            here = self.flown(p)
            for position in range(seg.announced, min(seg.announced + lookahead, len(seg))):
                if math.dist(here, tuple(seg.enu_m[position])) <= radius:
                    await self._announce_up_to(seg, position + 1)
                    break
