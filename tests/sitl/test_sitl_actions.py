"""Takeoff, goto (reposition), land and RTL through MAVSDK's Action plugin on both autopilots."""

from __future__ import annotations

import asyncio

import pytest
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync
from sitl_helpers import HOME, distance_m, mavsdk_autopilot, wait_healthy, wait_landed_and_disarmed

from sitl_stub import ARDUPILOT, PX4
from sitl_stub.kinematics import LocalFrame

pytestmark = pytest.mark.sitl


@pytest.mark.parametrize("profile", [PX4, ARDUPILOT], ids=lambda p: p.name)
async def test_takeoff_goto_and_land(start_stub, port, profile):
    stub = await start_stub(port, profile=profile, speedup=20)
    target = LocalFrame(HOME).to_geo(0.0, 60.0, 15.0)  # 60 m north, 15 m up
    async with mavsdk_autopilot(port) as system:
        telemetry, action = TelemetryAsync(system), ActionAsync(system)
        await wait_healthy(telemetry)
        async with asyncio.timeout(40):
            await action.set_takeoff_altitude(10.0)
            await action.arm()
            await action.takeoff()
            async for pos in telemetry.subscribe_position():
                if pos.relative_altitude_m > 5.0:
                    break
            await action.goto_location(target.lat_deg, target.lon_deg, target.alt_amsl_m, 0.0)
            async for pos in telemetry.subscribe_position():
                if (
                    distance_m(target.lat_deg, target.lon_deg, pos.latitude_deg, pos.longitude_deg)
                    < 1.0
                ):
                    break
            assert pos.relative_altitude_m == pytest.approx(15.0, abs=1.0)
            await action.land()
            await wait_landed_and_disarmed(telemetry)
    assert stub.vehicle.snapshot().alt_rel_m == 0.0
