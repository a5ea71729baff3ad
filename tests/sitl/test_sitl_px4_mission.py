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
    distance_m,
    lawnmower,
    mavsdk_autopilot,
    mission_finished,
    mission_plan,
    wait_healthy,
)

from sitl_stub import PX4

pytestmark = pytest.mark.sitl

# MAVSDK delivers position and progress callbacks on different threads, so their relative order
# is not exact: look for the closest approach among the positions around each progress event.
WINDOW = 10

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


async def fly_and_track(system, mission, telemetry, waypoints, timeout_s: float):
    """Start the uploaded mission; return (positions, progress events with position index).

    ``mission`` must be the MissionAsync that uploaded: a second MissionAsync on the same system
    gets no progress from MAVSDK.
    """
    positions = []
    reached = []  # (progress.current, index of the newest position when it arrived)

    async def track_positions():
        async for pos in telemetry.subscribe_position():
            positions.append((pos.latitude_deg, pos.longitude_deg, pos.relative_altitude_m))

    async def track_progress():
        last = 0
        async for progress in mission.subscribe_mission_progress():
            if progress.current > last:
                reached.append((progress.current, len(positions) - 1))
                last = progress.current
            if progress.current == progress.total == len(waypoints):
                return

    async with asyncio.timeout(timeout_s), asyncio.TaskGroup() as tg:
        pos_task = tg.create_task(track_positions())
        progress_task = tg.create_task(track_progress())
        await ActionAsync(system).arm()
        await mission.start_mission()
        await progress_task
        pos_task.cancel()
    return positions, reached


def assert_passed_every_waypoint(waypoints, positions, reached, radius_m):
    currents = [current for current, _ in reached]
    assert currents == list(range(1, len(waypoints) + 1)), "progress must run 1..N"
    for current, newest in reached:
        wp = waypoints[current - 1]
        window = positions[max(0, newest - WINDOW) : newest + WINDOW + 1]
        closest_m = min(distance_m(wp.lat_deg, wp.lon_deg, la, lo) for la, lo, _ in window)
        assert closest_m <= radius_m + 0.5, f"item {current - 1}: closest {closest_m:.1f} m"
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

        t0 = time.monotonic()
        positions, reached = await fly_and_track(
            system, mission, telemetry, waypoints, MISSION_WALL_LIMIT_S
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

        async def status_text(needle: str) -> str:
            async for status in telemetry.subscribe_status_text():
                if needle in status.text:
                    return status.text
            raise AssertionError("status text stream ended")

        async with asyncio.timeout(30):
            refusal = asyncio.create_task(status_text("currently not available"))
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
