"""`companion fly --control observe`: a test-side pilot flies the in-process sitl_stub (in an
order of its own choosing) while the companion, connected through the real MAVSDK library,
only listens, measures and localizes. The companion must send no vehicle command."""

from __future__ import annotations

import asyncio
import math
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import common as mavlink
from sitl_helpers import HOME

from companion.config import load_mission, with_overrides
from companion.fieldlog import read_field_log
from companion.flight.options import FlightOptions
from companion.flight.runner import fly
from companion.flight.types import Home, Waypoint
from companion.flight.waypoints import plan_waypoints, resolve_origin
from sitl_stub import PX4

pytestmark = pytest.mark.sitl

REPO = Path(__file__).resolve().parents[2]
VEHICLE_COMMANDS = {
    mavlink.MAV_CMD_COMPONENT_ARM_DISARM, mavlink.MAV_CMD_NAV_TAKEOFF, mavlink.MAV_CMD_DO_SET_MODE,
    mavlink.MAV_CMD_MISSION_START, mavlink.MAV_CMD_DO_REPOSITION, mavlink.MAV_CMD_NAV_LAND,
    mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH,
}


def _command(command: int, *params: float) -> mavlink.MAVLink_command_long_message:
    padded = [*params, *[0.0] * (7 - len(params))]
    msg = mavlink.MAVLink_command_long_message(1, 1, command, 0, *padded)
    msg._header = mavlink.MAVLink_header(msg.id, srcSystem=250, srcComponent=190)  # the pilot
    return msg


async def _pilot(stub, handle, waypoints: list[Waypoint], alt_rel_m: float,
                 observed: Path) -> None:
    """Once the companion observes (its field log says it connected), arm, take off and
    reposition through the waypoints, last to first."""
    async with asyncio.timeout(60):
        # neither the field log nor the stub's ground truth has a stream to await: polled
        while not _connected(observed):  # noqa: ASYNC110
            await asyncio.sleep(0.05)
        while not _accepts_arm(stub, handle):  # noqa: ASYNC110
            await asyncio.sleep(0.2)
        handle(_command(mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan,
                        alt_rel_m))
        while stub.vehicle.snapshot().alt_rel_m < 0.95 * alt_rel_m:  # noqa: ASYNC110
            await asyncio.sleep(0.05)
        for lat, lon in [(w.lat_deg, w.lon_deg) for w in reversed(waypoints)]:
            handle(_command(mavlink.MAV_CMD_DO_REPOSITION, -1, 1, 0, math.nan, lat, lon,
                            HOME.alt_amsl_m + alt_rel_m))
            while True:
                snap = stub.vehicle.snapshot()
                north = (snap.lat_deg - lat) * 111_195.0
                east = (snap.lon_deg - lon) * 111_195.0 * math.cos(math.radians(lat))
                if math.hypot(north, east) < 0.3:
                    break
                await asyncio.sleep(0.02)


def _connected(log_path: Path) -> bool:
    """Whether the field log says the companion is connected (a few lines: read whole)."""
    return log_path.exists() and '"connected"' in log_path.read_text()


def _accepts_arm(stub, handle) -> bool:
    handle(_command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1))
    return stub.vehicle.snapshot().armed


async def test_observe_measures_as_the_pilot_flies_and_commands_nothing(
        start_stub, port, tmp_path: Path) -> None:
    mission = with_overrides(load_mission(REPO / "missions" / "paper.yaml"), {
        "origin": {"lat_deg": HOME.lat_deg, "lon_deg": HOME.lon_deg, "alt_m": HOME.alt_amsl_m},
        "survey.width_m": 90.0, "survey.height_m": 60.0, "radio.shadowing_sigma_db": 1.0,
        "radio.simulated_target_enu_m": (40.0, 25.0, 0.0)})
    stub = await start_stub(port, profile=PX4, speedup=20)
    received = []
    handle = stub.vehicle.handle

    def recording(msg) -> None:  # what reaches the vehicle over the link, from the companion
        received.append(msg)
        handle(msg)

    stub.vehicle.handle = recording
    home = Home(lat_deg=HOME.lat_deg, lon_deg=HOME.lon_deg, alt_amsl_m=HOME.alt_amsl_m)
    _, waypoints = plan_waypoints(mission, resolve_origin(mission, home), home)
    log_path = tmp_path / "observed.jsonl"
    async with asyncio.TaskGroup() as tg:
        tg.create_task(_pilot(stub, handle, waypoints, mission.flight.altitude_m, log_path))
        summary = await fly(mission, FlightOptions(url=f"udpin://127.0.0.1:{port}",
                                                   log_path=log_path, strategy="CUM",
                                                   reference="DRL", control="observe",
                                                   mission_timeout_s=90), lambda _: None)
    log = read_field_log(log_path)
    # waypoint 0 sits 20 m above home: the pilot's climb passes through it first
    assert [m.waypoint_index for m in log.measurements] == [0, *range(11, 0, -1)]
    assert summary.measurements == 12
    names = [e.name for e in log.events]
    assert "uploaded" not in names
    assert "return_to_launch" not in names
    commands = [m for m in received if m.get_type() in ("COMMAND_LONG", "COMMAND_INT")
                and m.command in VEHICLE_COMMANDS]
    assert commands == []
    assert not [m for m in received if m.get_type().startswith("MISSION_")]
