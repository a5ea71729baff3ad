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
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from dataclasses import dataclass

import numpy as np
import pytest
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.mission import MissionAsync, MissionError
from mavsdk.asyncio.plugins.mission_raw import MissionItem as RawItem
from mavsdk.asyncio.plugins.mission_raw import MissionRawAsync
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync
from pymavlink.dialects.v20 import ardupilotmega as mavlink
from sitl_helpers import (
    HOME,
    MavClient,
    Waypoint,
    free_udp_port,
    mavsdk_autopilot,
    mission_finished,
    mission_plan,
    status_text,
    wait_healthy,
)

from sitl_stub import ARDUPILOT, PX4, AutopilotProfile, SitlStub
from sitl_stub.altitude import AltitudeModel
from sitl_stub.kinematics import LocalFrame

pytestmark = pytest.mark.sitl

FRAME = LocalFrame(HOME)
ALT_REL_M = 20.0
M = mavlink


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


def enu_m(lat_deg: float, lon_deg: float) -> tuple[float, float]:
    east_m, north_m, _ = FRAME.to_enu(lat_deg, lon_deg, 0.0)
    return east_m, north_m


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


# -- corners ----------------------------------------------------------------------------------

U_TURN = [(0.0, 0.0), (90.0, 0.0), (90.0, 30.0), (0.0, 30.0)]
"""East along 90 m, a 90-degree corner at (90, 0), a 30 m connecting leg north, a 90-degree
corner at (90, 30), west again: the turn at the end of each track of the paper survey."""


@asynccontextmanager
async def ground_truth(stub: SitlStub, last_seq: int) -> AsyncIterator[list[tuple[float, ...]]]:
    """Snapshots of the vehicle, one per simulation tick: (t_sim_s, east_m, north_m, up_m,
    ground_speed_m_s, mission_reached_seq); on leaving the block, until mission item
    ``last_seq`` is reached."""
    track: list[tuple[float, ...]] = []
    done = asyncio.Event()

    async def poll() -> None:
        while True:
            s = stub.vehicle.snapshot()
            if not track or s.t_sim_s > track[-1][0]:
                track.append((s.t_sim_s, *enu_m(s.lat_deg, s.lon_deg), s.alt_rel_m,
                              s.ground_speed_m_s, s.mission_reached_seq))
            if s.mission_reached_seq >= last_seq:
                done.set()
            await asyncio.sleep(0.002)

    task = asyncio.create_task(poll())
    try:
        yield track
        async with asyncio.timeout(120):
            await done.wait()
    finally:
        task.cancel()


def raw_items(profile: AutopilotProfile, waypoints: list[Waypoint]) -> list[RawItem]:
    """The U-turn for MissionRaw: PX4 flies the waypoints; ArduPilot needs home at seq 0 and a
    NAV_TAKEOFF first."""
    items = []
    if profile is ARDUPILOT:
        items.append(RawItem(0, M.MAV_FRAME_GLOBAL, M.MAV_CMD_NAV_WAYPOINT, 1, 1, 0.0, 0.0, 0.0,
                             0.0, round(HOME.lat_deg * 1e7), round(HOME.lon_deg * 1e7),
                             HOME.alt_amsl_m, 0))
        items.append(RawItem(1, M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_CMD_NAV_TAKEOFF, 0, 1,
                             0.0, 0.0, 0.0, math.nan, 0, 0, ALT_REL_M, 0))
    for wp in waypoints:
        current = int(not items)  # MAVSDK wants the first item current
        items.append(RawItem(len(items), M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                             M.MAV_CMD_NAV_WAYPOINT, current, 1, 0.0, 2.0, 0.0, math.nan,
                             round(wp.lat_deg * 1e7), round(wp.lon_deg * 1e7), wp.alt_rel_m, 0))
    return items


async def fly_u_turn(start_stub, port: int, profile: AutopilotProfile,
                     speedup: float) -> np.ndarray:
    """Fly U_TURN with MAVSDK's MissionRaw at 10 m/s; the ground truth from the first waypoint
    until the last is reached."""
    speed = {"MPC_XY_CRUISE": 10.0} if profile is PX4 else {"WPNAV_SPEED": 1000.0}
    stub = await start_stub(port, profile=profile, speedup=speedup, param_overrides=speed)
    items = raw_items(profile, rows_east(U_TURN))
    async with mavsdk_autopilot(port) as system:
        raw, telemetry = MissionRawAsync(system), TelemetryAsync(system)
        action = ActionAsync(system)
        await wait_healthy(telemetry)
        await raw.upload_mission(items)
        async with ground_truth(stub, last_seq=len(items) - 1) as track:
            await action.arm()
            if profile is ARDUPILOT:
                await action.takeoff()
            await raw.start_mission()
    first = 2 if profile is ARDUPILOT else 0  # from the first waypoint to the last
    return np.array([row for row in track if first <= row[5] < len(items) - 1])


def corner_figures(path: np.ndarray) -> dict[str, float]:
    """At the corner (90, 0): how close the path passes, the slowest speed within 3 m, how far
    it overshoots east; on the connecting leg: the top speed; at (90, 30): the overshoot north.
    Each is as robust as can be to how densely the path is sampled; a figure the path gives no
    sample for is infinite."""
    _, e, n, _, speed, _ = path.T
    gap = np.hypot(e - 90.0, n)

    def top(values: np.ndarray, where: np.ndarray) -> float:
        return float(values[where].max()) if where.any() else math.inf

    return {
        "closest_m": max_distance_from_path_m(np.array([(90.0, 0.0)]), path[:, 1:3]),
        "slowest_m_s": -top(-speed, gap < 3.0),
        "overshoot_m": top(e, gap < 15.0) - 90.0,
        "leg_peak_m_s": top(speed, (np.abs(e - 90.0) < 3.0) & (n > 5.0) & (n < 25.0)),
        "second_overshoot_m": top(n, np.hypot(e - 90.0, n - 30.0) < 15.0) - 30.0,
    }


def max_distance_from_path_m(points: np.ndarray, path: np.ndarray) -> float:
    """The farthest any of ``points`` (east, north) lies from the polyline ``path``."""
    p0, p1 = path[:-1], path[1:]
    seg = p1 - p0
    length2 = np.maximum((seg * seg).sum(axis=1), 1e-12)
    worst = 0.0
    for point in points:
        along = np.clip(((point - p0) * seg).sum(axis=1) / length2, 0.0, 1.0)
        nearest = p0 + along[:, None] * seg
        worst = max(worst, float(np.sqrt(((nearest - point) ** 2).sum(axis=1)).min()))
    return worst


@pytest.mark.parametrize("profile", [PX4, ARDUPILOT], ids=["px4", "ardupilot"])
async def test_slows_into_a_90_degree_corner_the_same_at_any_speedup(start_stub, profile):
    """Real PX4 passes within 0.2-0.8 m of the corner at 1.4-2.3 m/s, overshoots it by at most
    1.5 m and peaks at about 5.8 m/s on the 30 m leg between the corners of a U-turn. The stub's
    path is a function of simulated time only: the same at 5x as at 50x."""
    paths = {}
    for speedup in (5.0, 50.0):
        path = await fly_u_turn(start_stub, free_udp_port(), profile, speedup)
        paths[speedup] = path
        figures = corner_figures(path)
        assert figures["closest_m"] <= 1.0, figures
        assert 1.0 <= figures["slowest_m_s"] <= 2.5, figures
        assert figures["overshoot_m"] <= 2.0, figures
        assert figures["second_overshoot_m"] <= 2.0, figures
        assert 5.0 <= figures["leg_peak_m_s"] <= 6.5, figures
    # Every point the vehicle passed at 50x lies on its path at 5x (sampled 10 times as often).
    assert max_distance_from_path_m(paths[50.0][:, 1:3], paths[5.0][:, 1:3]) < 0.1


# -- mission progress -------------------------------------------------------------------------


@dataclass(frozen=True)
class Heard:
    """A message as a pymavlink ground station heard it, at the vehicle's time (the newest
    GLOBAL_POSITION_INT time_boot_ms before it, simulated seconds)."""

    t_sim_s: float
    msg: mavlink.MAVLink_message


def px4_items(waypoints: list[Waypoint]) -> list[mavlink.MAVLink_message]:
    """Each waypoint followed by DO_CHANGE_SPEED 10 m/s, as MAVSDK uploads a MissionPlan."""
    items = []
    for wp in waypoints:
        items.append(M.MAVLink_mission_item_int_message(
            1, 1, len(items), M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_CMD_NAV_WAYPOINT, 0, 1,
            0.0, 2.0, 0.0, math.nan, round(wp.lat_deg * 1e7), round(wp.lon_deg * 1e7),
            wp.alt_rel_m, M.MAV_MISSION_TYPE_MISSION))
        items.append(M.MAVLink_mission_item_int_message(
            1, 1, len(items), M.MAV_FRAME_MISSION, M.MAV_CMD_DO_CHANGE_SPEED, 0, 1, 1.0, 10.0,
            -1.0, 0.0, 0, 0, 0.0, M.MAV_MISSION_TYPE_MISSION))
    return items


def fly_px4_and_listen(client: MavClient, items: list[mavlink.MAVLink_message]) -> list[Heard]:
    """Upload, arm and start the mission as a pymavlink ground station; every position,
    MISSION_CURRENT and MISSION_ITEM_REACHED heard until the last item is reached."""
    client.recv(M.MAVLink_home_position_message, timeout_s=20.0)
    client.send(M.MAVLink_mission_count_message(1, 1, len(items), 0))
    while not isinstance(
        msg := client.recv((M.MAVLink_mission_request_int_message, M.MAVLink_mission_ack_message)),
        M.MAVLink_mission_ack_message,
    ):
        client.send(items[msg.seq])
    assert msg.type == M.MAV_MISSION_ACCEPTED
    for command, params in ((M.MAV_CMD_COMPONENT_ARM_DISARM, (1.0,)),
                            (M.MAV_CMD_MISSION_START, (0.0, 0.0))):
        client.send(M.MAVLink_command_long_message(1, 1, command, 0, *params,
                                                   *[0.0] * (7 - len(params))))
        ack = client.recv(M.MAVLink_command_ack_message, condition=lambda m, c=command:
                          m.command == c)
        assert ack.result == M.MAV_RESULT_ACCEPTED
    heard: list[Heard] = []
    t_sim_s = 0.0
    kinds = (M.MAVLink_global_position_int_message, M.MAVLink_mission_current_message,
             M.MAVLink_mission_item_reached_message)
    while True:
        msg = client.recv(kinds, timeout_s=30.0)
        if isinstance(msg, M.MAVLink_global_position_int_message):
            t_sim_s = msg.time_boot_ms / 1000.0
        heard.append(Heard(t_sim_s, msg))
        if isinstance(msg, M.MAVLink_mission_item_reached_message) and msg.seq == len(items) - 1:
            return heard


def test_px4_tells_progress_late_on_its_mission_current_stream(start_cli_stub):
    """Real PX4: MISSION_CURRENT moves on from 0.2 s before to 0.7 s after (p10/p90; median
    0.23 s after) the closest approach to the waypoint just passed, a median 2.2 m (p90 7 m,
    max 8 m) past it; MISSION_CURRENT comes about once a simulated second and
    MISSION_ITEM_REACHED is repeated beside it."""
    client = start_cli_stub("--autopilot", "px4", "--speedup", "20").client
    waypoints = rows_east([(0.0, 0.0), (300.0, 0.0), (300.0, 30.0), (0.0, 30.0),
                           (0.0, 60.0), (300.0, 60.0)])
    heard = fly_px4_and_listen(client, px4_items(waypoints))

    positions = np.array([(h.t_sim_s, *enu_m(h.msg.lat / 1e7, h.msg.lon / 1e7)) for h in heard
                          if isinstance(h.msg, M.MAVLink_global_position_int_message)])
    currents = [h for h in heard if isinstance(h.msg, M.MAVLink_mission_current_message)]
    lags_s, past_m = [], []
    for before, after in itertools.pairwise(currents):
        if after.msg.seq == before.msg.seq or after.msg.seq % 2:
            continue  # no change, or onto a DO_CHANGE_SPEED
        passed = waypoints[after.msg.seq // 2 - 1]
        e_m, n_m = enu_m(passed.lat_deg, passed.lon_deg)
        gap = np.hypot(positions[:, 1] - e_m, positions[:, 2] - n_m)
        window = (positions[:, 0] > after.t_sim_s - 8.0) & (positions[:, 0] <= after.t_sim_s)
        closest = int(np.argmin(np.where(window, gap, np.inf)))
        now = int(np.searchsorted(positions[:, 0], after.t_sim_s, side="right")) - 1
        lags_s.append(after.t_sim_s - positions[closest, 0])
        past_m.append(gap[now])
    assert len(lags_s) == len(waypoints) - 1  # every waypoint's change was heard
    lags, past = np.array(lags_s), np.array(past_m)
    assert 0.0 <= np.median(lags) <= 0.6, lags
    assert np.percentile(lags, 10) >= -0.4, lags
    assert 0.4 <= np.percentile(lags, 90) <= 1.0, lags
    assert 1.0 <= np.median(past) <= 4.0, past
    assert past.max() <= 10.0, past

    intervals = np.diff([h.t_sim_s for h in currents])
    assert 0.9 <= np.median(intervals) <= 1.1
    reached = [h.msg.seq for h in heard
               if isinstance(h.msg, M.MAVLink_mission_item_reached_message)]
    assert len(reached) > 2 * len(set(reached))  # repeated with MISSION_CURRENT


async def test_mavsdk_still_sees_every_item_of_a_px4_mission(start_stub, port):
    """The late MISSION_CURRENT does not break MAVSDK's mission progress: 1..N, then
    finished."""
    await start_stub(port, profile=PX4, speedup=20)
    waypoints = rows_east([(0.0, 0.0), (90.0, 0.0), (90.0, 30.0), (0.0, 30.0)])
    async with mavsdk_autopilot(port) as system:
        mission, telemetry = MissionAsync(system), TelemetryAsync(system)
        await wait_healthy(telemetry)
        await mission.set_return_to_launch_after_mission(False)
        await mission.upload_mission(mission_plan(waypoints))
        seen = []
        async with asyncio.timeout(60):
            await ActionAsync(system).arm()
            await mission.start_mission()
            async for progress in mission.subscribe_mission_progress():
                if not seen or progress.current != seen[-1]:
                    seen.append(progress.current)
                if progress.current == progress.total == len(waypoints):
                    break
        assert await mission_finished(mission)
    assert seen[-len(waypoints):] == list(range(1, len(waypoints) + 1))
