"""The 121-waypoint survey through MAVSDK's MissionRaw plugin against the ArduPilot personality:
home at seq 0, NAV_TAKEOFF at seq 1, then the waypoints."""

from __future__ import annotations

import asyncio
import math
import time

import pytest
from mavsdk.asyncio.plugins.action import ActionAsync, ActionError
from mavsdk.asyncio.plugins.mission import MissionAsync, MissionError
from mavsdk.asyncio.plugins.mission_raw import MissionItem as RawItem
from mavsdk.asyncio.plugins.mission_raw import MissionRawAsync, MissionRawError
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync
from pymavlink.dialects.v20 import ardupilotmega as mavlink
from sitl_helpers import (
    HOME,
    closest_m,
    fly_and_track,
    lawnmower,
    mavsdk_autopilot,
    mission_finished,
    positions_around,
    status_text,
    wait_healthy,
)

from sitl_stub import ARDUPILOT, GpsConfig

pytestmark = pytest.mark.sitl

ACCEPTANCE_RADIUS_M = 2.0
TAKEOFF_ALT_M = 20.0


def raw_mission(waypoints, *, with_takeoff: bool = True) -> list[RawItem]:
    """Home (seq 0, AMSL), optional NAV_TAKEOFF, then fly-through waypoints (relative alt)."""
    home = RawItem(
        0,
        mavlink.MAV_FRAME_GLOBAL,
        mavlink.MAV_CMD_NAV_WAYPOINT,
        1,
        1,
        0.0,
        0.0,
        0.0,
        0.0,
        round(HOME.lat_deg * 1e7),
        round(HOME.lon_deg * 1e7),
        HOME.alt_amsl_m,
        0,
    )
    items = [home]
    if with_takeoff:
        items.append(
            RawItem(
                1,
                mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                mavlink.MAV_CMD_NAV_TAKEOFF,
                0,
                1,
                0.0,
                0.0,
                0.0,
                math.nan,
                0,
                0,
                TAKEOFF_ALT_M,
                0,
            )
        )
    for wp in waypoints:
        items.append(
            RawItem(
                len(items),
                mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                mavlink.MAV_CMD_NAV_WAYPOINT,
                0,
                1,
                0.0,
                ACCEPTANCE_RADIUS_M,
                0.0,
                math.nan,
                round(wp.lat_deg * 1e7),
                round(wp.lon_deg * 1e7),
                wp.alt_rel_m,
                0,
            )
        )
    return items


def raw_fields(item: RawItem) -> tuple:
    return (item.seq, item.frame, item.command, item.autocontinue, item.x, item.y, item.z)


async def test_ardupilot_121_waypoint_survey_through_mission_raw(start_stub, port):
    stub = await start_stub(
        port, profile=ARDUPILOT, speedup=50, param_overrides={"WPNAV_SPEED": 1000.0}
    )
    waypoints = lawnmower()
    items = raw_mission(waypoints)
    async with mavsdk_autopilot(port) as system:
        assert (await system.autopilot_type()).name == "ARDUPILOT"
        raw, telemetry, action = (
            MissionRawAsync(system),
            TelemetryAsync(system),
            ActionAsync(system),
        )
        await wait_healthy(telemetry)
        async with asyncio.timeout(30):
            await raw.upload_mission(items)
            downloaded = await raw.download_mission()
        assert [raw_fields(i) for i in downloaded] == [raw_fields(i) for i in items]

        async def start():
            await action.arm()
            await action.takeoff()  # MAVSDK switches Copter to GUIDED first
            await raw.start_mission()  # AUTO + MISSION_START

        t0 = time.monotonic()
        positions, reached = await fly_and_track(start, raw, telemetry, len(items), 60)
        wall_s = time.monotonic() - t0
        assert await mission_finished(raw)
    assert wall_s < 60.0
    # Raw progress counts MAVLink seqs: home (0) is skipped, takeoff (1) and waypoints follow.
    assert [c for c, _ in reached][-len(waypoints) :] == list(range(3, len(items) + 1))
    for current, newest in reached:
        if current < 3:
            continue
        wp = waypoints[current - 3]
        assert closest_m(wp, positions_around(positions, newest)) <= ACCEPTANCE_RADIUS_M + 0.5
    assert stub.vehicle.mission.items[0].x == round(HOME.lat_deg * 1e7)


async def test_ardupilot_refuses_auto_without_takeoff_item(start_stub, port):
    stub = await start_stub(port, profile=ARDUPILOT, speedup=20)
    async with mavsdk_autopilot(port) as system:
        raw, telemetry, action = (
            MissionRawAsync(system),
            TelemetryAsync(system),
            ActionAsync(system),
        )
        await wait_healthy(telemetry)
        await raw.upload_mission(raw_mission(lawnmower()[:3], with_takeoff=False))
        async with asyncio.timeout(20):
            refusal = asyncio.create_task(status_text(telemetry, "Auto: Missing Takeoff Cmd"))
            await action.arm()
            with pytest.raises(MissionRawError, match=r"ERROR|DENIED"):
                await raw.start_mission()
            await refusal
    assert stub.vehicle.mode.name != "AUTO"
    assert not stub.vehicle.in_air


async def test_ardupilot_mission_plugin_download_fails_on_home_frame(start_stub, port):
    await start_stub(port, profile=ARDUPILOT, speedup=20)
    async with mavsdk_autopilot(port) as system:
        await wait_healthy(TelemetryAsync(system))
        await MissionRawAsync(system).upload_mission(raw_mission(lawnmower()[:3]))
        with pytest.raises(MissionError, match="UNSUPPORTED"):
            await MissionAsync(system).download_mission()


async def test_arm_refused_before_gps_fix(start_stub, port):
    await start_stub(port, profile=ARDUPILOT, speedup=1, gps=GpsConfig(warmup_s=60.0))
    async with mavsdk_autopilot(port) as system:
        with pytest.raises(ActionError, match=r"TEMPORARILY_REJECTED|DENIED"):
            await ActionAsync(system).arm()
