"""sitl_stub flies like the real autopilots where the companion can tell (issue 22).

The figures it is held to were measured on PX4 v1.16 SIH flying the paper survey with MAVSDK
(docs/sitl_stub.md, "What it simulates"). Paths and times are judged on the vehicle's own state
and timestamps (ground-truth snapshots, MAVLink time_boot_ms), never on the wall clock, so the
tests hold on a loaded machine.
"""

from __future__ import annotations

import asyncio
import itertools
import math

import pytest
from mavsdk.asyncio.plugins.mission import MissionAsync, MissionError
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync
from sitl_helpers import (
    HOME,
    Waypoint,
    mavsdk_autopilot,
    mission_plan,
    status_text,
)

from sitl_stub import PX4
from sitl_stub.kinematics import LocalFrame

pytestmark = pytest.mark.sitl

FRAME = LocalFrame(HOME)
ALT_REL_M = 20.0


def rows_east(corners_m: list[tuple[float, float]], spacing_m: float = 30.0) -> list[Waypoint]:
    """Waypoints every ``spacing_m`` along straight legs joining ``corners_m`` (east, north m
    about home), as the paper survey has them."""
    points = [corners_m[0]]
    for (e0, n0), (e1, n1) in itertools.pairwise(corners_m):
        steps = max(1, round(math.hypot(e1 - e0, n1 - n0) / spacing_m))
        points += [(e0 + (e1 - e0) * k / steps, n0 + (n1 - n0) * k / steps)
                   for k in range(1, steps + 1)]
    waypoints = []
    for east_m, north_m in points:
        geo = FRAME.to_geo(east_m, north_m, 0.0)
        waypoints.append(Waypoint(lat_deg=geo.lat_deg, lon_deg=geo.lon_deg, alt_rel_m=ALT_REL_M))
    return waypoints


# -- health after boot ------------------------------------------------------------------------


async def test_px4_is_healthy_only_about_7_s_after_boot(start_stub, port):
    """Real PX4 SIH: global position, home and armable about 7 s of simulated time after a cold
    start; before that a switch to Mission is refused with "Switching to Mission is currently
    not available"."""
    stub = await start_stub(port, profile=PX4, speedup=1)
    async with mavsdk_autopilot(port) as system:
        mission, telemetry = MissionAsync(system), TelemetryAsync(system)
        await mission.upload_mission(mission_plan(rows_east([(0.0, 0.0), (30.0, 0.0)])))
        refusal = asyncio.create_task(status_text(telemetry, "Switching to Mission"))
        assert stub.vehicle.t_sim_s < 5.0
        with pytest.raises(MissionError):
            await mission.start_mission()
        async with asyncio.timeout(10):
            assert await refusal == "Switching to Mission is currently not available"
        refused_at_s = stub.vehicle.t_sim_s
        async with asyncio.timeout(20):
            async for health in telemetry.subscribe_health():
                if stub.vehicle.t_sim_s < 6.0:
                    assert not (health.is_global_position_ok and health.is_home_position_ok
                                and health.is_armable)
                if health.is_global_position_ok and health.is_home_position_ok and \
                        health.is_armable:
                    break
        healthy_at_s = stub.vehicle.t_sim_s
    assert refused_at_s < 6.0
    assert 6.0 <= healthy_at_s <= 9.0
