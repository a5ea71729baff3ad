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

import numpy as np
import pytest
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.mission import MissionAsync, MissionError
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync
from sitl_helpers import (
    HOME,
    Waypoint,
    mavsdk_autopilot,
    mission_plan,
    status_text,
    wait_healthy,
)

from sitl_stub import ARDUPILOT, PX4, AutopilotProfile
from sitl_stub.altitude import AltitudeModel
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


# -- altitude ---------------------------------------------------------------------------------


async def test_px4_cruises_below_the_mission_altitude_in_the_home_frame(start_stub, port):
    """PX4 reports home a few decimetres below the configured 0 m, so a cruise at 20 m above
    home reads 19.5-19.65 m in the configured home's ENU frame; the relative altitude wanders
    by a decimetre or two (real PX4: up_m median 19.50-19.65, p5 19.3-19.5; relative std 0.1)."""
    await start_stub(port, profile=PX4, speedup=50)
    waypoints = rows_east([(0.0, 0.0), (300.0, 0.0), (300.0, 30.0), (0.0, 30.0)])
    async with mavsdk_autopilot(port) as system:
        mission, telemetry = MissionAsync(system), TelemetryAsync(system)
        await wait_healthy(telemetry)
        home = await telemetry.home()
        await mission.set_return_to_launch_after_mission(False)
        await mission.upload_mission(mission_plan(waypoints))
        reports: list[tuple[float, float]] = []

        async def cruise() -> None:
            async for pos in telemetry.subscribe_position():
                if pos.relative_altitude_m > ALT_REL_M - 1.0:  # the climb is over
                    reports.append((pos.absolute_altitude_m - HOME.alt_amsl_m,
                                    pos.relative_altitude_m))

        async with asyncio.timeout(60):
            positions = asyncio.create_task(cruise())
            await ActionAsync(system).arm()
            await mission.start_mission()
            async for progress in mission.subscribe_mission_progress():
                if progress.current == progress.total == len(waypoints):
                    break
            positions.cancel()
    up_m, rel_m = np.array(reports).T
    assert -0.5 <= home.absolute_altitude_m - HOME.alt_amsl_m <= -0.14
    assert 19.3 <= np.median(up_m) <= 19.8
    assert np.percentile(up_m, 95) - np.percentile(up_m, 5) >= 0.15
    assert np.median(up_m - rel_m) == pytest.approx(home.absolute_altitude_m, abs=0.01)
    assert abs(np.median(rel_m) - ALT_REL_M) < 0.2


@pytest.mark.parametrize(
    ("profile", "low_m", "high_m"), [(PX4, -0.5, -0.14), (ARDUPILOT, 0.0, 0.0)]
)
def test_home_offset_is_drawn_per_boot_from_the_seed(profile: AutopilotProfile, low_m: float,
                                                     high_m: float):
    offsets = [AltitudeModel(profile.altitude, seed=seed).home_offset_m for seed in range(20)]
    assert all(low_m <= o <= high_m for o in offsets)
    assert AltitudeModel(profile.altitude, seed=3).home_offset_m == offsets[3]  # seeded
    if low_m < high_m:
        assert len(set(offsets)) == len(offsets)  # boot to boot


@pytest.mark.parametrize(("profile", "max_error_m"), [(PX4, 0.5), (ARDUPILOT, 0.3)])
def test_hold_error_wanders_within_decimetres(profile: AutopilotProfile, max_error_m: float):
    model = AltitudeModel(profile.altitude, seed=1)
    errors = []
    for _ in range(20_000):  # 1,000 simulated seconds
        model.step(0.05)
        errors.append(model.hold_error_m)
    errors_m = np.array(errors)
    assert np.abs(errors_m).max() < max_error_m
    assert np.std(errors_m) > 0.03  # it does wander
    assert np.abs(np.diff(errors_m)).max() < 0.05  # smoothly: a Gauss-Markov process
