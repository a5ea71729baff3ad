"""Is the vehicle free? What it is doing that another flight may own, read before the companion
sends it a command or a mission: a vehicle already armed (in the air, or flying another ground
station's mission) is not taken over without ``--take-over``.

Read from what the vehicle streams unasked (the heartbeat's armed flag and mode; the landed
state and mission progress where it streams them) and its mission read back (a read that
changes nothing there). A multicopter in the air is armed, so disarmed means idle on the
ground. It works through the vehicle adapter's surface (:class:`WatchedVehicle`); no mavsdk
import here.
"""

from __future__ import annotations

import logging
from collections.abc import AsyncIterator, Awaitable
from typing import Any, Protocol

from companion.errors import VehicleError
from companion.flight.types import Autopilot

log = logging.getLogger(__name__)

MAV_CMD_NAV_WAYPOINT = 16
MISSION_READ_TIMEOUT_S = 3.0


class WatchedVehicle(Protocol):
    """What the take-over check needs of the vehicle adapter."""

    autopilot: Autopilot
    telemetry: Any
    mission_raw: Any

    async def call(self, what: str, coro: Awaitable[Any], timeout_s: float = ...) -> Any: ...

    async def first_value(self, what: str, stream: AsyncIterator[Any]) -> Any | None: ...


async def activity(vehicle: WatchedVehicle) -> str | None:
    """What the vehicle is doing, as a phrase ("armed, in the air, mode MISSION, mission
    waypoint 12 of 121"), or None when it is disarmed."""
    if not await vehicle.first_value("armed state", vehicle.telemetry.subscribe_armed()):
        return None
    mode = await vehicle.first_value("flight mode", vehicle.telemetry.subscribe_flight_mode())
    mode_name = str(getattr(mode, "name", "UNKNOWN"))
    # what MAVSDK holds, not a subscription: that would ask the vehicle for the stream
    in_air = await vehicle.call("in-air state", vehicle.telemetry.in_air())
    parts = ["armed", "in the air" if in_air else "", f"mode {mode_name}"]
    if mode_name == "MISSION":
        parts.append(await _mission_place(vehicle))
    return ", ".join(part for part in parts if part)


async def _mission_place(vehicle: WatchedVehicle) -> str:
    """Where the vehicle is in the mission it flies: "mission waypoint 12 of 40" (MAVSDK knows
    the current item; the waypoints are read back from the vehicle), or "" when it does not
    say."""
    progress = await vehicle.first_value("mission progress",
                                         vehicle.mission_raw.subscribe_mission_progress())
    if progress is None:
        return ""
    current = int(getattr(progress, "current", 0))
    try:
        items = await vehicle.call("mission download", vehicle.mission_raw.download_mission(),
                                   MISSION_READ_TIMEOUT_S)
    except VehicleError as e:
        log.info("%s; its waypoint count is not known", e)
        return f"mission item {current}"
    first = 1 if vehicle.autopilot is Autopilot.ARDUPILOT else 0  # ArduPilot's seq 0: home
    seqs = [i.seq for i in items if i.command == MAV_CMD_NAV_WAYPOINT and i.seq >= first]
    flying = sum(seq < current for seq in seqs) + 1
    return f"mission waypoint {min(flying, len(seqs))} of {len(seqs)}"
