#!/usr/bin/env python3
"""The project's conformance flight: a 5-waypoint mission flown by an independent MAVSDK 4.x
client (``mavsdk.asyncio`` only, nothing of sitl_stub), for sitl_stub's PX4 personality or a
real PX4 SITL.

    python tests/sitl/conformance_flight.py --url udpin://127.0.0.1:14540

Connect -> health (global position and home ok, armable) -> upload 5 waypoints -> download them
and compare -> arm -> start -> progress and position until the mission is finished -> RTL ->
landed and disarmed near home. Every wait follows the vehicle's own telemetry streams and is
bounded by a wall-clock timeout (seconds). Exit code 0 when every check passes, 1 otherwise.
"""

from __future__ import annotations

import argparse
import asyncio
import math
import sys
import time
from collections.abc import AsyncIterator, Sequence
from contextlib import asynccontextmanager
from dataclasses import dataclass, field

from mavsdk import LogLevel, log_subscribe
from mavsdk.asyncio import ComponentType, Configuration, Mavsdk, MavsdkError, System
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.mission import MissionAsync, MissionItem, MissionPlan
from mavsdk.asyncio.plugins.telemetry import LandedState, Position, TelemetryAsync

EARTH_RADIUS_M = 6378137.0
# The mission: (north m, east m, altitude m above home) of each waypoint, a 40 m box and back.
LEGS_M = (
    (40.0, 0.0, 15.0),
    (40.0, 40.0, 20.0),
    (0.0, 40.0, 20.0),
    (-20.0, 20.0, 15.0),
    (0.0, 0.0, 15.0),
)
ACCEPTANCE_RADIUS_M = 2.0
PASS_MARGIN_M = 2.0  # a waypoint is passed within its acceptance radius plus this
ALT_TOLERANCE_M = 1.0
LANDED_NEAR_HOME_M = 3.0
COMMAND_TIMEOUT_S = 30.0  # each upload, download and command


class ConformanceError(Exception):
    """A check of the flight failed; the message says which and why."""


@dataclass
class Track:
    """What the vehicle reported while flying the mission."""

    positions: list[Position] = field(default_factory=list)
    progress: list[int] = field(default_factory=list)  # progress.current, at each change

    def progress_at(self, total: int) -> bool:
        """True once progress has reached ``total`` items."""
        return bool(self.progress) and self.progress[-1] == total


T0_S = time.monotonic()


def log(text: str) -> None:
    """Print one line stamped with wall seconds since start."""
    print(f"[{time.monotonic() - T0_S:7.2f} s] {text}", flush=True)


@asynccontextmanager
async def within(timeout_s: float, what: str) -> AsyncIterator[None]:
    """Bound a wait by ``timeout_s`` wall seconds; a timeout fails the flight, naming ``what``."""
    try:
        async with asyncio.timeout(timeout_s):
            yield
    except TimeoutError:
        raise ConformanceError(f"{what}: not within {timeout_s} s") from None


def offset_deg(
    lat_deg: float, lon_deg: float, north_m: float, east_m: float
) -> tuple[float, float]:
    """WGS84 point ``north_m``/``east_m`` from the given one (flat earth, fine over a few km)."""
    dlat = math.degrees(north_m / EARTH_RADIUS_M)
    dlon = math.degrees(east_m / (EARTH_RADIUS_M * math.cos(math.radians(lat_deg))))
    return lat_deg + dlat, lon_deg + dlon


def distance_m(lat1_deg: float, lon1_deg: float, lat2_deg: float, lon2_deg: float) -> float:
    """Horizontal distance between two WGS84 points (flat earth), m."""
    north = math.radians(lat2_deg - lat1_deg) * EARTH_RADIUS_M
    east = math.radians(lon2_deg - lon1_deg) * EARTH_RADIUS_M * math.cos(math.radians(lat1_deg))
    return math.hypot(north, east)


def fly_through_item(
    lat_deg: float,
    lon_deg: float,
    alt_rel_m: float,
    speed_m_s: float,
    acceptance_radius_m: float,
) -> MissionItem:
    """A waypoint flown through (WGS84 deg, m above home, m/s, m); MAVSDK 4.x needs every field,
    NaN meaning "default"."""
    return MissionItem(
        latitude_deg=lat_deg,
        longitude_deg=lon_deg,
        relative_altitude_m=alt_rel_m,
        speed_m_s=speed_m_s,
        is_fly_through=True,
        gimbal_pitch_deg=math.nan,
        gimbal_yaw_deg=math.nan,
        camera_action=MissionItem.CameraAction.NONE,
        loiter_time_s=math.nan,
        camera_photo_interval_s=math.nan,
        acceptance_radius_m=acceptance_radius_m,
        yaw_deg=math.nan,
        camera_photo_distance_m=math.nan,
        vehicle_action=MissionItem.VehicleAction.NONE,
    )


def box_plan(home_lat_deg: float, home_lon_deg: float, speed_m_s: float) -> MissionPlan:
    """The five waypoints of LEGS_M about home."""
    items = []
    for north_m, east_m, alt_m in LEGS_M:
        lat, lon = offset_deg(home_lat_deg, home_lon_deg, north_m, east_m)
        items.append(fly_through_item(lat, lon, alt_m, speed_m_s, ACCEPTANCE_RADIUS_M))
    return MissionPlan(items)


def check_download(sent: MissionPlan, got: MissionPlan) -> None:
    """The downloaded plan must be the uploaded one (positions to 2e-7 deg, about 2 cm)."""
    if len(got.mission_items) != len(sent.mission_items):
        raise ConformanceError(
            f"downloaded {len(got.mission_items)} items, uploaded {len(sent.mission_items)}"
        )
    for i, (s, g) in enumerate(zip(sent.mission_items, got.mission_items, strict=True)):
        same = (
            abs(g.latitude_deg - s.latitude_deg) <= 2e-7
            and abs(g.longitude_deg - s.longitude_deg) <= 2e-7
            and math.isclose(g.relative_altitude_m, s.relative_altitude_m, abs_tol=1e-3)
            and math.isclose(g.speed_m_s, s.speed_m_s, abs_tol=1e-3)
            and math.isclose(g.acceptance_radius_m, s.acceptance_radius_m, abs_tol=1e-3)
            and g.is_fly_through == s.is_fly_through
        )
        if not same:
            raise ConformanceError(f"downloaded item {i} differs: sent {s}, got {g}")


async def connect(url: str, mavsdk: Mavsdk, timeout_s: float) -> System:
    """The first autopilot heard on ``url``."""
    await mavsdk.add_any_connection(url)
    system = await mavsdk.first_autopilot(timeout_s=timeout_s)
    if system is None:
        raise ConformanceError(f"no autopilot on {url} within {timeout_s} s")
    autopilot = await system.autopilot_type()
    log(f"autopilot {autopilot.name}, system id {await system.get_system_id()}")
    return system


async def wait_healthy(telemetry: TelemetryAsync, timeout_s: float) -> None:
    """Until global position and home are ok and the vehicle is armable."""
    async with within(timeout_s, "health"):
        async for health in telemetry.subscribe_health():
            if health.is_global_position_ok and health.is_home_position_ok and health.is_armable:
                log("healthy: global position, home, armable")
                return


async def fly_mission(
    mission: MissionAsync, telemetry: TelemetryAsync, total: int, timeout_s: float
) -> Track:
    """Start the uploaded mission (armed) and track position and progress until MAVSDK says it
    is finished, with progress at ``total``."""
    track = Track()

    async def follow_progress() -> None:
        async for progress in mission.subscribe_mission_progress():
            if track.progress[-1:] != [progress.current]:
                track.progress.append(progress.current)
                log(f"mission progress {progress.current}/{progress.total}")

    async with within(timeout_s, "mission finished"), asyncio.TaskGroup() as tasks:
        progress_task = tasks.create_task(follow_progress())
        await mission.start_mission()
        log("mission started")
        async for position in telemetry.subscribe_position():
            track.positions.append(position)
            if track.progress_at(total) and await mission.is_mission_finished():
                break
        progress_task.cancel()
    return track


def check_track(track: Track, plan: MissionPlan) -> None:
    """Progress only rose, up to every item, and each waypoint was passed at its altitude."""
    total = len(plan.mission_items)
    if track.progress != sorted(track.progress) or not track.progress_at(total):
        raise ConformanceError(f"progress {track.progress} does not rise to {total}")
    for i, item in enumerate(plan.mission_items):
        miss_m = min(
            (
                distance_m(item.latitude_deg, item.longitude_deg, p.latitude_deg, p.longitude_deg)
                for p in track.positions
                if abs(p.relative_altitude_m - item.relative_altitude_m) <= ALT_TOLERANCE_M
            ),
            default=math.inf,
        )
        if miss_m > item.acceptance_radius_m + PASS_MARGIN_M:
            raise ConformanceError(f"waypoint {i} missed: closest {miss_m:.1f} m at its altitude")


async def wait_landed_and_disarmed(telemetry: TelemetryAsync, timeout_s: float) -> None:
    """Until the vehicle is on the ground and disarmed."""
    async with within(timeout_s, "landed and disarmed"):
        async for landed in telemetry.subscribe_landed_state():
            if landed == LandedState.ON_GROUND:
                break
        async for armed in telemetry.subscribe_armed():
            if not armed:
                break


async def conformance_flight(args: argparse.Namespace) -> None:
    """The whole flight; raises ConformanceError on the first failed check or timeout, or the
    MavsdkError of a request the vehicle refused."""
    config = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    async with Mavsdk(config) as mavsdk:
        system = await connect(args.url, mavsdk, args.connect_timeout)
        telemetry, action, mission = (
            TelemetryAsync(system),
            ActionAsync(system),
            MissionAsync(system),
        )
        await wait_healthy(telemetry, args.health_timeout)
        home = await telemetry.home()
        plan = box_plan(home.latitude_deg, home.longitude_deg, args.speed)
        async with within(COMMAND_TIMEOUT_S, "upload"):
            await mission.set_return_to_launch_after_mission(False)  # RTL is commanded below
            await mission.upload_mission(plan)
        log(f"uploaded {len(plan.mission_items)} waypoints")
        async with within(COMMAND_TIMEOUT_S, "download"):
            downloaded = await mission.download_mission()
        check_download(plan, downloaded)
        log("downloaded the same waypoints")
        async with within(COMMAND_TIMEOUT_S, "arm"):
            await action.arm()
        log("armed")
        track = await fly_mission(mission, telemetry, len(plan.mission_items), args.mission_timeout)
        check_track(track, plan)
        log(
            f"mission finished: progress {track.progress[-1]}/{len(plan.mission_items)}, "
            f"{len(track.positions)} positions, every waypoint passed"
        )
        async with within(COMMAND_TIMEOUT_S, "return to launch"):
            await action.return_to_launch()
        log("returning to launch")
        await wait_landed_and_disarmed(telemetry, args.land_timeout)
        here = await telemetry.position()
        from_home_m = distance_m(
            home.latitude_deg, home.longitude_deg, here.latitude_deg, here.longitude_deg
        )
        if from_home_m > LANDED_NEAR_HOME_M:
            raise ConformanceError(f"landed {from_home_m:.1f} m from home")
        log(f"landed and disarmed {from_home_m:.1f} m from home")


def quiet_mavsdk(level: LogLevel, msg: str, _file: str, _line: int) -> bool:
    """Print MAVSDK's warnings and errors, drop its debug chatter (True = handled)."""
    if level >= LogLevel.WARN:
        log(f"mavsdk {level.name}: {msg}")
    return True


def main(argv: Sequence[str] | None = None) -> int:
    """Fly it; exit code 0 on success, 1 on the first failure (printed)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--url", default="udpin://127.0.0.1:14540")
    parser.add_argument("--speed", type=float, default=8.0, help="mission speed, m/s")
    parser.add_argument("--connect-timeout", type=float, default=30.0, help="s")
    parser.add_argument("--health-timeout", type=float, default=60.0, help="s")
    parser.add_argument("--mission-timeout", type=float, default=300.0, help="s")
    parser.add_argument("--land-timeout", type=float, default=180.0, help="s")
    args = parser.parse_args(argv)
    log_subscribe(quiet_mavsdk)
    try:
        asyncio.run(conformance_flight(args))
    except (ConformanceError, MavsdkError) as e:  # a failed check, timeout or refused request
        log(f"FAILED: {type(e).__name__}: {e}")
        return 1
    log("conformance flight passed")
    return 0


if __name__ == "__main__":
    sys.exit(main())
