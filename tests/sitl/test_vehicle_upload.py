"""A mission upload the vehicle gives up on is tried again: PX4 goes quiet (MAVSDK reports
TIMEOUT), ArduPilot sends MAV_MISSION_OPERATION_CANCELLED (MAVSDK: TRANSFER_CANCELLED)."""

from __future__ import annotations

import logging

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink
from test_vehicle_start import _home, _waypoints

from companion.flight.vehicle import MavsdkVehicle
from sitl_stub import ARDUPILOT, PX4

pytestmark = pytest.mark.sitl


@pytest.mark.parametrize(("profile", "reason"), [(PX4, "TIMEOUT"),
                                                 (ARDUPILOT, "TRANSFER_CANCELLED")])
async def test_an_upload_the_vehicle_gives_up_is_tried_again(
        start_stub, port, caplog, profile, reason) -> None:
    stub = await start_stub(port, profile=profile, speedup=10.0, abandon_uploads=1)
    caplog.set_level(logging.WARNING, logger="companion.flight.vehicle")
    waypoints = _waypoints()
    async with MavsdkVehicle(f"udpin://127.0.0.1:{port}") as vehicle:
        await vehicle.upload(waypoints, await _home(stub), 10.0, 2.0)
    retries = [r.getMessage() for r in caplog.records if "retrying" in r.getMessage()]
    assert len(retries) == 1
    assert retries[0].startswith(f"mission upload failed: {reason} (attempt 1 of")
    first = 1 if profile is ARDUPILOT else 0  # ArduPilot's item 0 is home
    stored = [(i.x, i.y) for i in stub.vehicle.mission.stored_items()[first:]
              if i.command == mavlink.MAV_CMD_NAV_WAYPOINT]
    assert stored == [(round(w.lat_deg * 1e7), round(w.lon_deg * 1e7)) for w in waypoints]
