"""The 121-waypoint survey through MAVSDK's Mission plugin against the PX4 personality."""

from __future__ import annotations

import asyncio
import time

import pytest
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.mission import MissionAsync
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync
from sitl_helpers import (
    HOME,
    closest_m,
    distance_m,
    fly_and_track,
    lawnmower,
    mavsdk_autopilot,
    mission_finished,
    mission_plan,
    positions_around,
    status_text,
    wait_healthy,
)

from sitl_stub import PX4

pytestmark = pytest.mark.sitl

MISSION_WALL_LIMIT_S = 60.0
ACCEPTANCE_RADIUS_M = 2.0


async def test_mavsdk_sees_px4_autopilot(start_stub, port):
    stub = await start_stub(port, profile=PX4, system_id=7)
    async with mavsdk_autopilot(port) as system:
        assert await system.get_system_id() == 7
        assert await system.has_autopilot()
        assert (await system.autopilot_type()).name == "PX4"
        await wait_healthy(TelemetryAsync(system))
    assert stub.vehicle.home is not None


def assert_passed_every_waypoint(waypoints, positions, reached, radius_m):
    currents = [current for current, _ in reached]
    assert currents == list(range(1, len(waypoints) + 1)), "progress must run 1..N"
    for current, newest in reached:
        wp = waypoints[current - 1]
        window = positions_around(positions, newest)
        closest = closest_m(wp, window)
        assert closest <= radius_m + 0.5, f"item {current - 1}: closest {closest:.1f} m"
        assert min(abs(alt - wp.alt_rel_m) for *_, alt in window) < 1.0


async def test_121_waypoint_survey_uploads_downloads_and_flies(start_stub, port):
    stub = await start_stub(port, profile=PX4, speedup=50)
    waypoints = lawnmower()
    assert len(waypoints) == 121
    plan = mission_plan(waypoints, acceptance_radius_m=ACCEPTANCE_RADIUS_M)
    async with mavsdk_autopilot(port) as system:
        mission, telemetry = MissionAsync(system), TelemetryAsync(system)
        await wait_healthy(telemetry)
        await mission.set_return_to_launch_after_mission(False)
        async with asyncio.timeout(30):
            await mission.upload_mission(plan)
            downloaded = await mission.download_mission()
        assert len(downloaded.mission_items) == len(plan.mission_items)
        for sent, got in zip(plan.mission_items, downloaded.mission_items, strict=True):
            assert got.latitude_deg == pytest.approx(sent.latitude_deg, abs=2e-7)
            assert got.longitude_deg == pytest.approx(sent.longitude_deg, abs=2e-7)
            assert got.relative_altitude_m == pytest.approx(sent.relative_altitude_m)
            assert got.speed_m_s == pytest.approx(sent.speed_m_s)
            assert got.acceptance_radius_m == pytest.approx(sent.acceptance_radius_m)
            assert got.is_fly_through == sent.is_fly_through

        async def start():
            await ActionAsync(system).arm()
            await mission.start_mission()

        t0 = time.monotonic()
        positions, reached = await fly_and_track(
            start, mission, telemetry, len(waypoints), MISSION_WALL_LIMIT_S
        )
        wall_s = time.monotonic() - t0
        assert await mission_finished(mission)
    assert wall_s < MISSION_WALL_LIMIT_S
    assert_passed_every_waypoint(waypoints, positions, reached, ACCEPTANCE_RADIUS_M)
    assert stub.vehicle.mission.retransmissions == 0  # a clean link needs no re-requests
    assert stub.vehicle.cruise_speed_m_s == 10.0  # the plan's DO_CHANGE_SPEED items took effect


async def test_mission_check_delay_acks_start_but_stays_in_hold(start_stub, port):
    stub = await start_stub(port, profile=PX4, speedup=10, mission_check_s=20.0)
    async with mavsdk_autopilot(port) as system:
        mission, telemetry = MissionAsync(system), TelemetryAsync(system)
        await wait_healthy(telemetry)
        await mission.upload_mission(mission_plan(lawnmower()[:3]))
        async with asyncio.timeout(30):
            refusal = asyncio.create_task(status_text(telemetry, "currently not available"))
            await ActionAsync(system).arm()
            await mission.start_mission()  # ACKed, as PX4 does, but not done
            await refusal
            assert stub.vehicle.mode.name == "AUTO.LOITER"
            checked_at_s = stub.vehicle.t_sim_s + 20.0
            async for _ in telemetry.subscribe_position():  # retry once the check is over
                if stub.vehicle.t_sim_s > checked_at_s:
                    break
            await ActionAsync(system).arm()  # the preflight auto-disarm may have struck meanwhile
            await mission.start_mission()
            async for mode in telemetry.subscribe_flight_mode():
                if mode.name == "MISSION":
                    break


async def test_return_to_launch_after_mission_lands_at_home(start_stub, port):
    stub = await start_stub(port, profile=PX4, speedup=50)
    async with mavsdk_autopilot(port) as system:
        mission, telemetry = MissionAsync(system), TelemetryAsync(system)
        await wait_healthy(telemetry)
        await mission.set_return_to_launch_after_mission(True)  # MAVSDK appends an RTL item
        await mission.upload_mission(mission_plan(lawnmower()[:4]))
        async with asyncio.timeout(30):
            await ActionAsync(system).arm()
            await mission.start_mission()
            async for in_air in telemetry.subscribe_in_air():
                if in_air:
                    break
            async for armed in telemetry.subscribe_armed():
                if not armed:
                    break
        assert await mission.is_mission_finished()
    truth = stub.vehicle.snapshot()
    assert truth.alt_rel_m == 0.0
    assert distance_m(HOME.lat_deg, HOME.lon_deg, truth.lat_deg, truth.lon_deg) < 1.0
