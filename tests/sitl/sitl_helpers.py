"""Helpers for flying sitl_stub with the real MAVSDK library over loopback UDP.

The 121-waypoint lawnmower generator here is a stand-in until the companion's planner exists.
"""

from __future__ import annotations

import asyncio
import json
import math
import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import AsyncIterator, Awaitable, Callable, Iterator
from contextlib import asynccontextmanager, contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from conformance_flight import fly_through_item
from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
from mavsdk.asyncio.plugins.mission import MissionPlan
from mavsdk.asyncio.plugins.telemetry import LandedState
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sitl_stub import GeoPoint
from sitl_stub.kinematics import LocalFrame

HOME = GeoPoint(lat_deg=35.7275, lon_deg=-78.6960, alt_amsl_m=0.0)
REPO_ROOT = Path(__file__).resolve().parents[2]
CONFORMANCE_SCRIPT = REPO_ROOT.parent / "shared" / "conformance" / "mavsdk_mission_flight.py"
CONNECT_TIMEOUT_S = 10.0
HEALTH_TIMEOUT_S = 20.0
# MAVSDK delivers position and progress callbacks on different threads, so their relative order
# is not exact, and PX4 tells progress on its 1 Hz MISSION_CURRENT stream, up to 1 s of
# simulated time after the vehicle passed the waypoint: look for the closest approach among the
# positions around each progress event (2 s either side at 10 Hz, 4 s at the 5 Hz a 50x stub
# sends).
WINDOW = 20

Position = tuple[float, float, float]  # latitude, longitude (deg), altitude above home (m)


@dataclass(frozen=True, kw_only=True)
class Waypoint:
    """A survey waypoint: WGS84 degrees, altitude in metres relative to home."""

    lat_deg: float
    lon_deg: float
    alt_rel_m: float


def lawnmower(
    home: GeoPoint = HOME,
    *,
    width_m: float = 300.0,
    height_m: float = 300.0,
    track_spacing_m: float = 30.0,
    waypoint_spacing_m: float = 30.0,
    alt_rel_m: float = 20.0,
) -> list[Waypoint]:
    """Boustrophedon survey centred on ``home``: north-south tracks stepping east.

    300 x 300 m with 30 m spacing gives 11 tracks of 11 waypoints (121 in all).
    """
    frame = LocalFrame(home)
    n_tracks = round(width_m / track_spacing_m) + 1
    n_points = round(height_m / waypoint_spacing_m) + 1
    points = []
    for track in range(n_tracks):
        east_m = -width_m / 2 + track * track_spacing_m
        rows = range(n_points) if track % 2 == 0 else reversed(range(n_points))
        for row in rows:
            north_m = -height_m / 2 + row * waypoint_spacing_m
            geo = frame.to_geo(east_m, north_m, 0.0)
            points.append(Waypoint(lat_deg=geo.lat_deg, lon_deg=geo.lon_deg, alt_rel_m=alt_rel_m))
    return points


def mission_plan(
    waypoints: list[Waypoint], *, speed_m_s: float = 10.0, acceptance_radius_m: float = 2.0
) -> MissionPlan:
    """A MAVSDK MissionPlan flying through every waypoint."""
    return MissionPlan(
        [
            fly_through_item(wp.lat_deg, wp.lon_deg, wp.alt_rel_m, speed_m_s, acceptance_radius_m)
            for wp in waypoints
        ]
    )


def distance_m(lat1_deg: float, lon1_deg: float, lat2_deg: float, lon2_deg: float) -> float:
    """Flat-earth horizontal distance in metres (fine over a few km)."""
    frame = LocalFrame(GeoPoint(lat_deg=lat1_deg, lon_deg=lon1_deg, alt_amsl_m=0.0))
    east_m, north_m, _ = frame.to_enu(lat2_deg, lon2_deg, 0.0)
    return math.hypot(east_m, north_m)


def free_udp_port() -> int:
    """A UDP port on 127.0.0.1 that nothing is bound to right now."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


@asynccontextmanager
async def mavsdk_autopilot(port: int) -> AsyncIterator[object]:
    """Connect MAVSDK as a ground station listening on ``port``; yield the autopilot System."""
    config = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    async with Mavsdk(config) as mavsdk:
        await mavsdk.add_any_connection(f"udpin://127.0.0.1:{port}")
        system = await mavsdk.first_autopilot(timeout_s=CONNECT_TIMEOUT_S)
        assert system is not None, f"no autopilot on udp port {port}"
        yield system


async def wait_healthy(telemetry: object) -> None:
    """Wait until MAVSDK reports global position, home and armable."""
    async with asyncio.timeout(HEALTH_TIMEOUT_S):
        async for health in telemetry.subscribe_health():
            if health.is_global_position_ok and health.is_home_position_ok and health.is_armable:
                return


async def status_text(telemetry: object, needle: str) -> str:
    """The first STATUSTEXT from the vehicle that contains ``needle``."""
    async for status in telemetry.subscribe_status_text():  # type: ignore[attr-defined]
        if needle in status.text:
            return status.text
    raise AssertionError("status text stream ended")


async def wait_landed_and_disarmed(telemetry: object) -> None:
    """Wait until MAVSDK reports the vehicle on the ground, then disarmed."""
    async for landed in telemetry.subscribe_landed_state():  # type: ignore[attr-defined]
        if landed == LandedState.ON_GROUND:
            break
    async for armed in telemetry.subscribe_armed():  # type: ignore[attr-defined]
        if not armed:
            break


async def fly_and_track(
    start: Callable[[], Awaitable[None]],
    mission: object,
    telemetry: object,
    total: int,
    timeout_s: float,
) -> tuple[list[Position], list[tuple[int, int]]]:
    """Run ``start()`` (arm and start the uploaded mission) and follow the flight until progress
    reaches ``total``; return (positions, progress events with the index of the newest position
    when each arrived).

    ``mission`` (MissionAsync or MissionRawAsync) must be the one that uploaded: a second one on
    the same system gets no progress from MAVSDK.
    """
    positions: list[Position] = []
    reached: list[tuple[int, int]] = []

    async def track_positions() -> None:
        async for pos in telemetry.subscribe_position():  # type: ignore[attr-defined]
            positions.append((pos.latitude_deg, pos.longitude_deg, pos.relative_altitude_m))

    async def track_progress() -> None:
        last = 0
        async for progress in mission.subscribe_mission_progress():  # type: ignore[attr-defined]
            if progress.current > last:
                reached.append((progress.current, len(positions) - 1))
                last = progress.current
            if progress.current == progress.total == total:
                return

    async with asyncio.timeout(timeout_s), asyncio.TaskGroup() as tg:
        pos_task = tg.create_task(track_positions())
        progress_task = tg.create_task(track_progress())
        await start()
        await progress_task
        pos_task.cancel()
    return positions, reached


def positions_around(positions: list[Position], newest: int) -> list[Position]:
    """The positions within WINDOW of index ``newest``."""
    return positions[max(0, newest - WINDOW) : newest + WINDOW + 1]


def closest_m(wp: Waypoint, positions: list[Position]) -> float:
    """Closest horizontal approach of ``positions`` to ``wp``, m."""
    return min(distance_m(wp.lat_deg, wp.lon_deg, lat, lon) for lat, lon, _ in positions)


@contextmanager
def stub_process(log_path: Path, *args: str) -> Iterator[subprocess.Popen[bytes]]:
    """Run ``python -m sitl_stub ARGS`` (output to ``log_path``); stop it with SIGINT."""
    env = {**os.environ, "PYTHONPATH": str(REPO_ROOT)}
    with log_path.open("wb") as log:
        proc = subprocess.Popen(
            [sys.executable, "-m", "sitl_stub", *args],
            cwd=REPO_ROOT,
            env=env,
            stdout=log,
            stderr=subprocess.STDOUT,
        )
        try:
            yield proc
        finally:
            if proc.poll() is None:
                proc.send_signal(signal.SIGINT)
                try:
                    proc.wait(timeout=10)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait(timeout=10)


def messages_within(sock: socket.socket, mav: mavlink.MAVLink,
                    timeout_s: float) -> list[mavlink.MAVLink_message]:
    """Every MAVLink message ``sock`` receives within ``timeout_s`` seconds, parsed by ``mav``."""
    got: list[mavlink.MAVLink_message] = []
    deadline = time.monotonic() + timeout_s
    while (remaining := deadline - time.monotonic()) > 0:
        sock.settimeout(remaining)
        try:
            data, _ = sock.recvfrom(65535)
        except TimeoutError:
            break
        got += mav.parse_buffer(data) or []
    return got


class MavClient:
    """A minimal blocking MAVLink 2 ground station on a UDP port (pymavlink, not MAVSDK).

    It listens on 127.0.0.1:``port`` (the stub sends there with ``udpout``) and replies to
    whoever last sent to it.
    """

    def __init__(self, port: int, system_id: int = 255, component_id: int = 190) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", port))
        self.mav = mavlink.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
        self.mav.robust_parsing = True
        self._peer: tuple[str, int] | None = None
        self._pending: list[mavlink.MAVLink_message] = []

    def close(self) -> None:
        self.sock.close()

    def send(self, msg: mavlink.MAVLink_message) -> None:
        assert self._peer is not None, "no vehicle heard yet"
        self.sock.sendto(msg.pack(self.mav), self._peer)
        self.mav.seq = (self.mav.seq + 1) % 256

    def recv(
        self,
        msg_type: type[mavlink.MAVLink_message] | tuple[type[mavlink.MAVLink_message], ...],
        timeout_s: float = 5.0,
        condition: Callable[[mavlink.MAVLink_message], bool] = lambda _m: True,
    ) -> mavlink.MAVLink_message:
        """The next message of ``msg_type`` satisfying ``condition`` (TimeoutError if none)."""
        deadline = time.monotonic() + timeout_s
        while True:
            while self._pending:
                msg = self._pending.pop(0)
                if isinstance(msg, msg_type) and condition(msg):
                    return msg
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                names = " or ".join(t.__name__ for t in (
                    msg_type if isinstance(msg_type, tuple) else (msg_type,)))
                raise TimeoutError(f"no {names} within {timeout_s} s")
            self.sock.settimeout(remaining)
            try:
                data, self._peer = self.sock.recvfrom(65535)
            except TimeoutError:
                continue
            self._pending.extend(self.mav.parse_buffer(data) or [])

    def wait_vehicle(self, timeout_s: float = 10.0) -> mavlink.MAVLink_message:
        """The first HEARTBEAT from the vehicle."""
        return self.recv(mavlink.MAVLink_heartbeat_message, timeout_s)


@contextmanager
def mav_client(port: int) -> Iterator[MavClient]:
    """A MavClient that is closed afterwards."""
    client = MavClient(port)
    try:
        yield client
    finally:
        client.close()


async def mission_finished(plugin: object) -> bool:
    """MAVSDK's is_mission_finished, given a moment (at most 2 s): it follows MISSION_CURRENT's
    mission state, which can arrive a little after the last progress update."""
    for _ in range(40):
        if await plugin.is_mission_finished():  # type: ignore[attr-defined]
            return True
        await asyncio.sleep(0.05)
    return bool(await plugin.is_mission_finished())  # type: ignore[attr-defined]


def records_before(log_path: Path, event: str) -> list[dict[str, Any]]:
    """The field log's records, in line order, before its first ``event`` event."""
    records = []
    for line in log_path.read_text().splitlines():
        record = json.loads(line)
        if record["kind"] == "event" and record["name"] == event:
            return records
        records.append(record)
    raise AssertionError(f"no {event} event in {log_path}")
