"""Regression tests of what the fuzz flights (test_fuzz_link.py) found, each against the real
stub or relay over loopback UDP: commands with NaN/inf parameters, a NaN home, a truncated
datagram before a good one, unknown message ids, and mission items from a third party."""

from __future__ import annotations

import asyncio
import math
import random
import socket

import pytest
from fuzz_frames import unknown_v2
from pymavlink.dialects.v20 import ardupilotmega as mavlink
from sitl_helpers import MavClient, mav_client

from companion.link.key_file import generate_key
from companion.link.relay import Relay
from companion.link.transport import LinkUrl, open_transport
from sitl_stub import PX4

pytestmark = pytest.mark.sitl

NAN, INF = math.nan, math.inf
C = mavlink
DENIED, UNSUPPORTED = C.MAV_RESULT_DENIED, C.MAV_RESULT_UNSUPPORTED


async def ack_of(client: MavClient, command: int) -> int:
    msg = await asyncio.to_thread(client.recv, C.MAVLink_command_ack_message, 3.0,
                                  lambda m: m.command == command)
    return int(msg.result)


@pytest.mark.parametrize(("command", "params", "result"), [
    (C.MAV_CMD_REQUEST_MESSAGE, (NAN,), UNSUPPORTED),
    (C.MAV_CMD_REQUEST_MESSAGE, (INF,), UNSUPPORTED),
    (C.MAV_CMD_SET_MESSAGE_INTERVAL, (NAN, 1e5), DENIED),
    (C.MAV_CMD_SET_MESSAGE_INTERVAL, (C.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, NAN), DENIED),
    (C.MAV_CMD_GET_MESSAGE_INTERVAL, (-INF,), UNSUPPORTED),
    (C.MAV_CMD_DO_SET_MODE, (1, NAN, 0), DENIED),
    (C.MAV_CMD_DO_SET_MODE, (1, 1e12, 0), DENIED),
    (C.MAV_CMD_DO_SET_MISSION_CURRENT, (INF,), DENIED),
    (C.MAV_CMD_DO_SET_HOME, (0, 0, 0, 0, NAN, NAN, NAN), DENIED),
    (C.MAV_CMD_DO_SET_HOME, (0, 0, 0, 0, 35.0, INF, 0), DENIED),
])
async def test_non_finite_parameters_are_refused_and_change_nothing(
        start_stub, port: int, command: int, params: tuple[float, ...], result: int) -> None:
    stub = await start_stub(port, profile=PX4)
    with mav_client(port) as client:
        await asyncio.to_thread(client.wait_vehicle)
        await asyncio.to_thread(client.recv, C.MAVLink_home_position_message, 5.0)
        home, interval_us = stub.vehicle.home, stub.vehicle.telemetry.interval_us(
            C.MAVLINK_MSG_ID_GLOBAL_POSITION_INT)
        p = [*params, 0, 0, 0, 0, 0, 0, 0][:7]
        client.send(client.mav.command_long_encode(1, 1, command, 0, *p))
        assert await ack_of(client, command) == result
        # the simulation goes on (a NaN home made HOME_POSITION raise in it: the stub froze)
        await asyncio.to_thread(client.recv, C.MAVLink_home_position_message, 5.0)
    assert stub.vehicle.home == home
    assert stub.vehicle.telemetry.interval_us(C.MAVLINK_MSG_ID_GLOBAL_POSITION_INT) == interval_us
    assert stub._task is not None
    assert not stub._task.done()


async def test_a_truncated_datagram_does_not_swallow_the_next(start_stub, port: int) -> None:
    await start_stub(port, profile=PX4)
    with mav_client(port) as client:
        await asyncio.to_thread(client.wait_vehicle)
        good = client.mav.command_long_encode(1, 1, C.MAV_CMD_REQUEST_MESSAGE, 0,
                                              C.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 0, 0, 0, 0, 0, 0)
        frame = bytes(good.pack(client.mav))
        assert client._peer is not None
        client.sock.sendto(frame[:9], client._peer)
        client.sock.sendto(frame, client._peer)
        assert await ack_of(client, C.MAV_CMD_REQUEST_MESSAGE) == C.MAV_RESULT_ACCEPTED


async def test_unknown_message_ids_are_dropped_unremembered(start_stub, port: int) -> None:
    stub = await start_stub(port, profile=PX4)
    rng = random.Random(3)
    with mav_client(port) as client:
        await asyncio.to_thread(client.wait_vehicle)
        assert client._peer is not None
        for _ in range(500):
            client.sock.sendto(unknown_v2(rng, (255, 190)), client._peer)
        await asyncio.sleep(0.5)
    assert not any(i not in mavlink.mavlink_map for i in stub.vehicle._ignored_ids)


async def test_mission_items_from_a_third_party_do_not_touch_an_upload(
        start_stub, port: int) -> None:
    stub = await start_stub(port, profile=PX4)
    with mav_client(port) as client:
        await asyncio.to_thread(client.wait_vehicle)
        assert client._peer is not None
        third = mavlink.MAVLink(None, srcSystem=200, srcComponent=190)
        client.send(client.mav.mission_count_encode(1, 1, 1, 0))
        await asyncio.to_thread(client.recv, C.MAVLink_mission_request_int_message, 3.0)
        for seq in (0, 1, 60_000):  # expected, ahead, absurd; NaN altitude, latitude too big
            bad = third.mission_item_int_encode(1, 1, seq, 6, C.MAV_CMD_NAV_WAYPOINT, 0, 1, 0,
                                                0, 0, 0, 2_000_000_000, 0, NAN)
            client.sock.sendto(bytes(bad.pack(third)), client._peer)
        client.send(client.mav.mission_item_int_encode(
            1, 1, 0, 6, C.MAV_CMD_NAV_WAYPOINT, 0, 1, 0, 2, 0, NAN, 357_275_000, -786_960_000,
            20.0))
        ack = await asyncio.to_thread(client.recv, C.MAVLink_mission_ack_message, 3.0,
                                      lambda m: m.target_system == 255)
    assert ack.type == C.MAV_MISSION_ACCEPTED
    assert [(i.x, i.y, i.z) for i in stub.vehicle.mission.items] == [
        (357_275_000, -786_960_000, 20.0)]


async def test_a_nan_latitude_from_the_partner_is_refused(start_stub, port: int) -> None:
    stub = await start_stub(port, profile=PX4)
    with mav_client(port) as client:
        await asyncio.to_thread(client.wait_vehicle)
        client.send(client.mav.mission_count_encode(1, 1, 1, 0))
        await asyncio.to_thread(client.recv, C.MAVLink_mission_request_int_message, 3.0)
        client.send(client.mav.mission_item_encode(  # float MISSION_ITEM: NaN latitude
            1, 1, 0, 6, C.MAV_CMD_NAV_WAYPOINT, 0, 1, 0, 2, 0, 0, NAN, -78.696, 20.0))
        ack = await asyncio.to_thread(client.recv, C.MAVLink_mission_ack_message, 3.0)
    assert ack.type == C.MAV_MISSION_INVALID_PARAM5_X
    assert stub.vehicle.mission.items == ()
    assert stub._task is not None
    assert not stub._task.done()


def test_the_relay_parses_each_datagram_alone() -> None:
    """A truncated frame from MAVSDK's side, then a good one: the good one is signed and sent
    on (one parser across datagrams lost it)."""
    vehicle = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    vehicle.bind(("127.0.0.1", 0))
    vehicle.settimeout(2.0)
    url = LinkUrl.parse(f"udpout://127.0.0.1:{vehicle.getsockname()[1]}")
    relay = Relay(vehicle=open_transport(url), key=generate_key(), link_id=0,
                  require_signed=True, emit=lambda _record: None)
    try:
        mav = mavlink.MAVLink(None, srcSystem=245, srcComponent=190)
        frame = bytes(mav.heartbeat_encode(6, 8, 0, 0, 0).pack(mav))
        relay.from_gcs(frame[:7], ("127.0.0.1", 40000))
        relay.from_gcs(frame, ("127.0.0.1", 40000))
        got = mavlink.MAVLink(None).parse_buffer(vehicle.recvfrom(65535)[0]) or []
    finally:
        relay.close()
        vehicle.close()
    assert [m.get_type() for m in got] == ["HEARTBEAT"]
    assert relay.stats.to_vehicle == 1
