"""Starting an uploaded mission and seeing it start, on a vehicle that may not be ready.

Real PX4 refuses Mission mode ("Switching to Mission is currently not available") while it
checks a new mission or before it has a global position, and just after a cold start it can
enter Mission mode, say "Mission finished, landed" and stay on the ground until it disarms
itself. So a start is seen through: Mission mode, armed and, from the ground, in the air. A
refused start, or one that leaves the vehicle on the ground, is tried again after a backoff,
and the last failure names the vehicle's own reason (its status texts). A start whose
acknowledgement timed out (a lossy link) is seen through first: the vehicle may have started.

It works through the vehicle adapter's surface (:class:`StartingVehicle`, which
:class:`~companion.flight.vehicle.MavsdkVehicle` is); no mavsdk import here.
"""

from __future__ import annotations

import asyncio
import logging
import time
from collections.abc import Awaitable
from typing import Any, Protocol

from companion.errors import VehicleError
from companion.flight import mavsdk_log
from companion.flight.types import Autopilot

log = logging.getLogger(__name__)

START_ATTEMPTS = 6
START_BACKOFF_S = 1.0
START_BACKOFF_MAX_S = 8.0
"""A refused mission start is tried again after 1, 2, 4, 8, 8 s (START_ATTEMPTS in all)."""
START_REFUSALS = ("DENIED", "BUSY", "TEMPORARILY_REJECTED", "TIMEOUT")
"""MAVSDK results of a mission start that a later attempt may turn into a start."""
MISSION_MODE_WAIT_S = 5.0
UNDERWAY_WAIT_S = 20.0
"""After a start on the ground, how long (wall seconds) the vehicle is given to take off (PX4
disarms itself after COM_DISARM_PRFLT, 10 s of its time, when it stays on the ground)."""


class StartingVehicle(Protocol):
    """What starting a mission needs of the vehicle adapter."""

    autopilot: Autopilot
    telemetry: Any
    action: Any

    async def call(self, what: str, coro: Awaitable[Any]) -> Any: ...

    def mission_plugin(self) -> Any: ...


async def start_mission(vehicle: StartingVehicle, from_ground: bool = False) -> None:
    """Start the uploaded mission and see it start (module docstring); VehicleError after
    START_ATTEMPTS, naming the last reason and the vehicle's words."""
    start = vehicle.mission_plugin().start_mission
    began_s = time.monotonic()
    why = "no reason given"
    for attempt in range(1, START_ATTEMPTS + 1):
        tried_s = time.monotonic()
        try:
            await vehicle.call("mission start", start())
        except VehicleError as e:
            if e.result not in START_REFUSALS:
                raise
            if e.result == "TIMEOUT" and not await _not_started(vehicle, from_ground, tried_s):
                return  # its acknowledgement was lost, not the start
            why = f"{e}{its_words(tried_s)}"
        else:
            why = await _not_started(vehicle, from_ground, tried_s)
            if not why:
                return
        log.warning("mission did not start (attempt %d of %d): %s", attempt, START_ATTEMPTS,
                    why)
        if attempt == START_ATTEMPTS:
            break
        await asyncio.sleep(min(START_BACKOFF_S * 2 ** (attempt - 1), START_BACKOFF_MAX_S))
        if from_ground and not await vehicle.call("in-air state", vehicle.telemetry.in_air()):
            # a start that "finished" the mission on the ground leaves it at its end
            first = 1 if vehicle.autopilot is Autopilot.ARDUPILOT else 0  # ArduPilot: takeoff
            await vehicle.call("set current mission item",
                               vehicle.mission_plugin().set_current_mission_item(first))
        if not await vehicle.call("armed state", vehicle.telemetry.armed()):
            await vehicle.call("arm", vehicle.action.arm())
    raise VehicleError(f"the vehicle did not start the mission after {START_ATTEMPTS} attempts "
                       f"over {time.monotonic() - began_s:.0f} s: {why}")


async def _not_started(vehicle: StartingVehicle, from_ground: bool, tried_s: float) -> str:
    """After an accepted start: "" once the vehicle is in Mission mode, armed and (from the
    ground) in the air; else why not, in the vehicle's words where it gave any."""
    if not await _in_mission_mode(vehicle, MISSION_MODE_WAIT_S):
        return f"not in Mission mode {MISSION_MODE_WAIT_S:g} s after the start" + its_words(
            tried_s)
    if not await vehicle.call("armed state", vehicle.telemetry.armed()):
        # the start came after the autopilot's preflight auto-disarm (a lost or late start
        # command at a high sim speed): in Mission mode but disarmed on the ground
        return "in Mission mode but disarmed" + its_words(tried_s)
    if from_ground and not await _took_off(vehicle, UNDERWAY_WAIT_S):
        return (f"in Mission mode but still on the ground {UNDERWAY_WAIT_S:g} s after the "
                f"start" + its_words(tried_s))
    return ""


async def _took_off(vehicle: StartingVehicle, timeout_s: float) -> bool:
    """Whether the vehicle is in the air within ``timeout_s`` (False as soon as it disarms on
    the ground). Its mission-finished flag is no sign: MAVSDK's may still describe the last
    mission for a moment after the start."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if await vehicle.call("in-air state", vehicle.telemetry.in_air()):
            return True
        if not await vehicle.call("armed state", vehicle.telemetry.armed()):
            return False
        await asyncio.sleep(0.1)
    return False


async def _in_mission_mode(vehicle: StartingVehicle, timeout_s: float) -> bool:
    """Whether the vehicle reports Mission mode within ``timeout_s``."""
    try:
        async with asyncio.timeout(timeout_s):
            async for mode in vehicle.telemetry.subscribe_flight_mode():
                if mode.name == "MISSION":
                    return True
    except TimeoutError:
        return False
    return False


def its_words(since_s: float) -> str:
    """``; the vehicle said: "..."`` with its status texts since ``since_s`` (monotonic
    seconds, the last three), or "" when it said nothing."""
    texts = mavsdk_log.vehicle_texts(since_s)[-3:]
    return "; the vehicle said: " + " / ".join(f'"{t}"' for t in texts) if texts else ""
