"""Fault injection: a lossy link, latency with duplicates, the low-battery RTL failsafe and a
GPS glitch, each flown through MAVSDK."""

from __future__ import annotations

import asyncio

import pytest
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.mission import MissionAsync
from mavsdk.asyncio.plugins.telemetry import FlightMode, TelemetryAsync
from mavsdk.plugins.mission.mission import MissionError, MissionResult
from sitl_helpers import (
    HOME,
    distance_m,
    lawnmower,
    mavsdk_autopilot,
    mission_finished,
    mission_plan,
    status_text,
    wait_healthy,
    wait_landed_and_disarmed,
)

from companion.flight.vehicle import UPLOAD_ATTEMPTS
from sitl_stub import PX4, BatteryConfig, GpsConfig, LinkFaults

pytestmark = pytest.mark.sitl


async def fly_mission(system, mission, timeout_s: float) -> None:
    """Arm, start and wait until MAVSDK says the mission is finished."""
    async with asyncio.timeout(timeout_s):
        await ActionAsync(system).arm()
        await mission.start_mission()
        async for progress in mission.subscribe_mission_progress():
            if progress.total and progress.current == progress.total:
                break
    assert await mission_finished(mission)


async def upload_like_the_companion(mission: MissionAsync, plan) -> None:
    """Upload as `companion fly` does: MAVSDK's uploader gives up on an item after four
    unanswered sends, so at 10 % loss each way one upload in a few dozen times out against a
    real PX4 too (CI saw it here); a TIMEOUT is tried again, UPLOAD_ATTEMPTS times in all."""
    for attempt in range(1, UPLOAD_ATTEMPTS + 1):
        try:
            async with asyncio.timeout(40):
                await mission.upload_mission(plan)  # ~15 s: ~50 items re-requested after 0.25 s
            return
        except MissionError as e:
            if e.result is not MissionResult.TIMEOUT or attempt == UPLOAD_ATTEMPTS:
                raise


async def test_ten_percent_loss_upload_recovers_and_mission_completes(start_stub, port):
    faults = LinkFaults(loss_pct=10.0)
    # A lost COMMAND_ACK costs MAVSDK a 0.5 s wall retry, 25 s of simulated time at 50x: more
    # than PX4's 10 s preflight auto-disarm, so give the arm-to-start gap more room.
    stub = await start_stub(
        port,
        profile=PX4,
        speedup=50,
        faults=faults,
        seed=3,
        param_overrides={"COM_DISARM_PRFLT": 120.0},
    )
    plan = mission_plan(lawnmower())
    async with mavsdk_autopilot(port) as system:
        mission = MissionAsync(system)
        await wait_healthy(TelemetryAsync(system))
        await mission.set_return_to_launch_after_mission(False)
        await upload_like_the_companion(mission, plan)
        assert stub.vehicle.mission.retransmissions > 0  # re-requests did the recovering
        assert stub.link.stats.tx_dropped > 0
        assert stub.link.stats.rx_dropped > 0
        await fly_mission(system, mission, timeout_s=60)


async def test_latency_jitter_and_duplicates(start_stub, port):
    faults = LinkFaults(latency_ms=20.0, jitter_ms=10.0, duplicate_pct=20.0)
    stub = await start_stub(port, profile=PX4, speedup=50, faults=faults)
    async with mavsdk_autopilot(port) as system:
        mission = MissionAsync(system)
        await wait_healthy(TelemetryAsync(system))
        async with asyncio.timeout(60):
            await mission.upload_mission(mission_plan(lawnmower()[:22]))
        await fly_mission(system, mission, timeout_s=30)
    assert stub.link.stats.tx_duplicated > 0


async def test_low_battery_triggers_rtl_and_landing(start_stub, port):
    battery = BatteryConfig(start_pct=30.0, drain_pct_per_min=30.0, low_pct=20.0)
    await start_stub(port, profile=PX4, speedup=50, battery=battery)
    async with mavsdk_autopilot(port) as system:
        telemetry, mission = TelemetryAsync(system), MissionAsync(system)
        await wait_healthy(telemetry)
        await mission.upload_mission(mission_plan(lawnmower()))
        async with asyncio.timeout(60):
            warning = asyncio.create_task(status_text(telemetry, "Low battery"))
            await ActionAsync(system).arm()
            await mission.start_mission()
            async for mode in telemetry.subscribe_flight_mode():
                if mode == FlightMode.RETURN_TO_LAUNCH:
                    break
            await warning
            await wait_landed_and_disarmed(telemetry)
        assert not await mission.is_mission_finished()
        position = await telemetry.position()
        assert (
            distance_m(HOME.lat_deg, HOME.lon_deg, position.latitude_deg, position.longitude_deg)
            < 2.0
        )
        assert (await telemetry.battery()).remaining_percent < 20.0


async def test_gps_glitch_jumps_the_reported_position(start_stub, port):
    gps = GpsConfig(
        warmup_s=1.0, glitch_start_s=40.0, glitch_duration_s=20.0, glitch_north_m=50.0, noise_m=0.5
    )
    await start_stub(port, profile=PX4, speedup=10, gps=gps)
    async with mavsdk_autopilot(port) as system:
        telemetry = TelemetryAsync(system)
        await wait_healthy(telemetry)
        async with asyncio.timeout(30):
            before = await telemetry.position()
            async for health in telemetry.subscribe_health():
                if not health.is_global_position_ok:
                    break  # the glitch flags the GPS unhealthy
            glitched = await telemetry.position()
            async for health in telemetry.subscribe_health():
                if health.is_global_position_ok:
                    break
            after = await telemetry.position()
    jump_m = distance_m(
        before.latitude_deg, before.longitude_deg, glitched.latitude_deg, glitched.longitude_deg
    )
    assert jump_m == pytest.approx(50.0, abs=5.0)
    assert distance_m(HOME.lat_deg, HOME.lon_deg, after.latitude_deg, after.longitude_deg) < 5.0
