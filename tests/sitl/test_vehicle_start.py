"""Starting the survey on a vehicle that is not ready yet, and never over another flight: a
refused start is tried again with a backoff and fails naming the vehicle's reason; a vehicle
already armed is refused before anything is sent, unless --take-over."""

from __future__ import annotations

import asyncio
import logging
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink
from sitl_helpers import HOME, REPO_ROOT

from companion.errors import NeedsOptionError, VehicleError
from companion.flight import mission_start
from companion.flight.takeover import activity
from companion.flight.types import Home, Waypoint
from companion.flight.vehicle import MavsdkVehicle
from sitl_stub import PX4, GpsConfig, SitlStub

pytestmark = pytest.mark.sitl

SPEEDUP = 10.0
REFUSAL = "is currently not"  # PX4: "Switching to Mission is currently not available"


def _waypoints(n: int = 4) -> list[Waypoint]:
    """``n`` waypoints 30 m apart eastwards of the stub's home, 20 m up."""
    return [Waypoint(lat_deg=HOME.lat_deg, lon_deg=HOME.lon_deg + k * 3.3e-4, alt_rel_m=20.0)
            for k in range(n)]


async def _home(stub: SitlStub) -> Home:
    """The stub's home once it has one, with a 3-D fix (not waiting for its health: the GPS
    glitch of these tests keeps that false)."""
    async with asyncio.timeout(30):
        while stub.vehicle.home is None:  # noqa: ASYNC110  (the stub's own state, no event)
            await asyncio.sleep(0.05)
    home = stub.vehicle.home
    return Home(lat_deg=home.lat_deg, lon_deg=home.lon_deg, alt_amsl_m=home.alt_amsl_m)


async def test_a_refused_start_is_tried_again_until_the_vehicle_takes_it(
        start_stub, port, caplog) -> None:
    """A GPS glitch until 40 s of vehicle time: Mission mode is DENIED with PX4's words; the
    start is tried again with a backoff and the vehicle takes off once the glitch is over."""
    glitch_end_s = 40.0
    stub = await start_stub(port, profile=PX4, speedup=SPEEDUP, gps=GpsConfig(
        glitch_start_s=0.0, glitch_duration_s=glitch_end_s, glitch_north_m=0.0))
    caplog.set_level(logging.WARNING, logger="companion.flight.vehicle")
    async with MavsdkVehicle(f"udpin://127.0.0.1:{port}") as vehicle:
        home = await _home(stub)
        await vehicle.upload(_waypoints(), home, 10.0, 2.0)
        assert stub.vehicle.t_sim_s < glitch_end_s - 10  # the first start comes in the glitch
        await vehicle.arm_and_start()
        assert stub.vehicle.t_sim_s >= glitch_end_s
        assert await vehicle.telemetry.in_air()
    refusals = [r.getMessage() for r in caplog.records if "did not start" in r.getMessage()]
    assert refusals
    assert all("DENIED" in r and REFUSAL in r for r in refusals)


async def test_a_start_never_taken_fails_naming_the_vehicles_reason(
        start_stub, port, monkeypatch) -> None:
    monkeypatch.setattr(mission_start, "START_BACKOFF_S", 0.05)
    monkeypatch.setattr(mission_start, "START_BACKOFF_MAX_S", 0.1)
    stub = await start_stub(port, profile=PX4, speedup=SPEEDUP, gps=GpsConfig(
        glitch_start_s=0.0, glitch_duration_s=1e6, glitch_north_m=0.0))
    async with MavsdkVehicle(f"udpin://127.0.0.1:{port}") as vehicle:
        home = await _home(stub)
        await vehicle.upload(_waypoints(), home, 10.0, 2.0)
        with pytest.raises(VehicleError) as refused:
            await vehicle.arm_and_start()
    message = str(refused.value)
    assert f"after {mission_start.START_ATTEMPTS} attempts" in message
    assert "DENIED" in message
    assert REFUSAL in message
    assert "\n" not in message


async def _busy_stub(start_stub, port: int) -> SitlStub:
    """A stub flying a mission another client uploaded and started."""
    stub = await start_stub(port, profile=PX4, speedup=SPEEDUP)
    async with MavsdkVehicle(f"udpin://127.0.0.1:{port}") as other:
        home = await other.wait_ready()
        await other.upload(_waypoints(40), home, 5.0, 2.0)
        await other.arm_and_start()
        async with asyncio.timeout(30):
            while stub.vehicle.mission_reached < 1:  # noqa: ASYNC110
                await asyncio.sleep(0.05)
    return stub


def _received(stub: SitlStub) -> list[mavlink.MAVLink_message]:
    """Every message the stub's vehicle handles from now on (a spy on the real handler)."""
    seen: list[mavlink.MAVLink_message] = []
    handle = stub.vehicle.handle

    def spy(msg: mavlink.MAVLink_message) -> None:
        seen.append(msg)
        handle(msg)

    stub.vehicle.handle = spy  # type: ignore[method-assign]
    return seen


WE_SEND = {mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAV_CMD_COMPONENT_ARM_DISARM,
           mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_CMD_MISSION_START,
           mavlink.MAV_CMD_NAV_TAKEOFF, mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH,
           mavlink.MAV_CMD_DO_REPOSITION}
"""Commands a flight sends: none may reach a busy vehicle before the refusal."""


MAVSDK_ASKS = {mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE}
"""Streams MAVSDK's telemetry plugin asks for by itself as it starts (not the flight)."""


def _sent_by_a_flight(seen: list[mavlink.MAVLink_message]) -> list[str]:
    """The messages among ``seen`` that a flight sends (a mission, a mode, a command, the
    stream rates it reads)."""
    def ours(m: mavlink.MAVLink_message) -> bool:
        if m.get_type() in ("MISSION_COUNT", "MISSION_CLEAR_ALL", "SET_MODE",
                            "MISSION_SET_CURRENT"):
            return True
        if m.get_type() not in ("COMMAND_LONG", "COMMAND_INT") or m.command not in WE_SEND:
            return False
        return not (m.command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL
                    and int(m.param1) in MAVSDK_ASKS)

    return [f"{m.get_type()} {getattr(m, 'command', '')} {getattr(m, 'param1', '')}"
            for m in seen if ours(m)]


async def test_a_vehicle_in_another_flight_is_refused_before_anything_is_sent(
        start_stub, port, tmp_path: Path) -> None:
    """`companion fly --connect` to a vehicle already flying another client's mission: exit 2,
    one line naming what it is doing, no field log, and no command or mission reached it."""
    stub = await _busy_stub(start_stub, port)
    seen = _received(stub)
    log_path = tmp_path / "flight.jsonl"
    env = {**os.environ, "PYTHONPATH": str(REPO_ROOT)}
    began_s = time.monotonic()
    proc = await asyncio.create_subprocess_exec(
        sys.executable, "-m", "companion.cli", "fly", str(REPO_ROOT / "missions" / "paper.yaml"),
        "--connect", f"udpin://127.0.0.1:{port}", "--log", str(log_path),
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env, cwd=tmp_path)
    out, err = await asyncio.wait_for(proc.communicate(), 60)
    assert proc.returncode == 2, (out, err)
    lines = err.decode().strip().splitlines()
    assert len(lines) == 1, lines
    assert lines[0].startswith("NeedsOptionError: the vehicle on udpin://127.0.0.1:")
    for fact in ("armed", "in the air", "mode MISSION", "mission waypoint ", " of 40",
                 "--take-over"):
        assert fact in lines[0]
    assert not log_path.exists()
    assert time.monotonic() - began_s < 30
    assert _sent_by_a_flight(seen) == []
    assert stub.vehicle.mode.behaviour.value == "mission"  # still flying the other mission
    assert len(stub.vehicle.flyable_items()) == 80  # 40 waypoints, each with its speed


async def test_take_over_flies_a_busy_vehicle(start_stub, port) -> None:
    """Refused without --take-over (in the library too); with it, the new survey replaces the
    other mission and is flown."""
    stub = await _busy_stub(start_stub, port)
    url = f"udpin://127.0.0.1:{port}"
    with pytest.raises(NeedsOptionError, match="armed, in the air, mode MISSION"):
        async with MavsdkVehicle(url, take_over=False):
            pass  # pragma: no cover
    async with MavsdkVehicle(url, take_over=True) as vehicle:
        home = await vehicle.wait_ready()
        await vehicle.upload(_waypoints(4), home, 10.0, 2.0)
        await vehicle.arm_and_start()
        assert len(stub.vehicle.flyable_items()) == 8  # 4 waypoints, each with its speed
        async with asyncio.timeout(30):
            while stub.vehicle.mission_reached < 7:  # noqa: ASYNC110
                await asyncio.sleep(0.05)


async def test_a_vehicle_disarmed_on_the_ground_is_flown(start_stub, port) -> None:
    await start_stub(port, profile=PX4, speedup=SPEEDUP)
    async with MavsdkVehicle(f"udpin://127.0.0.1:{port}", take_over=False) as vehicle:
        assert await activity(vehicle) is None
