"""A MAVSDK command the vehicle refuses becomes a VehicleError that carries MAVSDK's result as
data (what the mission start's retry decides on), with the refusal in its one-line message."""

from __future__ import annotations

import asyncio

import pytest
from mavsdk.asyncio import MavsdkError
from mavsdk.plugins.action.action import ActionError, ActionResult
from mavsdk.plugins.mission.mission import MissionError, MissionResult

from companion.errors import VehicleError
from companion.flight.mission_start import START_REFUSALS
from companion.flight.vehicle import MavsdkVehicle


async def _raise(error: Exception) -> None:
    raise error


@pytest.mark.parametrize(("error", "result"), [
    (MissionError(MissionResult.DENIED, "start_mission()"), "DENIED"),
    (MissionError(MissionResult.TIMEOUT, "start_mission()"), "TIMEOUT"),
    (ActionError(ActionResult.COMMAND_DENIED, "arm()"), "COMMAND_DENIED"),
])
async def test_a_refusal_carries_mavsdks_result(error: MavsdkError, result: str) -> None:
    with pytest.raises(VehicleError) as caught:
        await MavsdkVehicle("udpin://127.0.0.1:14599").call("mission start", _raise(error))
    assert caught.value.result == result
    assert str(caught.value) == f"mission start failed: {result}"


async def test_our_own_timeout_is_no_mavsdk_result() -> None:
    """A call that outlasts its timeout is not MAVSDK's TIMEOUT (which the start's retry sees
    through): it has no result."""
    async def never() -> None:
        await asyncio.Event().wait()

    with pytest.raises(VehicleError, match=r"timed out after 0\.05 s") as caught:
        await MavsdkVehicle("udpin://127.0.0.1:14599").call("mission start", never(), 0.05)
    assert caught.value.result is None
    assert caught.value.result not in START_REFUSALS
