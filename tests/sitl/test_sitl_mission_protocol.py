"""The mission protocol spoken by a pymavlink ground station (not MAVSDK) to the CLI stub."""

from __future__ import annotations

import time

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink
from sitl_helpers import HOME, MavClient, lawnmower

pytestmark = pytest.mark.sitl

M = mavlink
ITEM_INT = M.MAVLink_mission_item_int_message
ACK = M.MAVLink_mission_ack_message
REQUEST_INT = M.MAVLink_mission_request_int_message
REQUEST = M.MAVLink_mission_request_message


def waypoint(seq: int, lat_deg: float, lon_deg: float, alt_rel_m: float = 20.0, **overrides):
    """A MISSION_ITEM_INT NAV_WAYPOINT for system 1 (keyword overrides: frame, command)."""
    fields = dict(frame=M.MAV_FRAME_GLOBAL_RELATIVE_ALT, command=M.MAV_CMD_NAV_WAYPOINT)
    fields.update(overrides)
    return M.MAVLink_mission_item_int_message(
        1,
        1,
        seq,
        fields["frame"],
        fields["command"],
        0,
        1,
        0.0,
        2.0,
        0.0,
        0.0,
        round(lat_deg * 1e7),
        round(lon_deg * 1e7),
        alt_rel_m,
        M.MAV_MISSION_TYPE_MISSION,
    )


def items_for(n: int) -> list:
    return [waypoint(i, wp.lat_deg, wp.lon_deg) for i, wp in enumerate(lawnmower()[:n])]


def upload(client: MavClient, items: list, request_type=REQUEST_INT) -> int:
    """Answer the vehicle's requests until its MISSION_ACK; return the ACK type."""
    client.send(M.MAVLink_mission_count_message(1, 1, len(items), 0))
    while True:
        msg = client.recv((request_type, ACK))
        if isinstance(msg, ACK):
            return msg.type
        client.send(items[msg.seq])


def download(client: MavClient, as_float: bool = False) -> list:
    client.send(M.MAVLink_mission_request_list_message(1, 1, 0))
    count = client.recv(M.MAVLink_mission_count_message).count
    items = []
    for seq in range(count):
        if as_float:
            client.send(M.MAVLink_mission_request_message(1, 1, seq, 0))
            items.append(
                client.recv(M.MAVLink_mission_item_message, condition=lambda m, s=seq: m.seq == s)
            )
        else:
            client.send(M.MAVLink_mission_request_int_message(1, 1, seq, 0))
            items.append(client.recv(ITEM_INT, condition=lambda m, s=seq: m.seq == s))
    client.send(M.MAVLink_mission_ack_message(1, 1, M.MAV_MISSION_ACCEPTED, 0))
    return items


def key(item) -> tuple:
    return (item.seq, item.frame, item.command, item.param2, item.x, item.y, item.z)


@pytest.fixture
def px4(start_cli_stub):
    """A pymavlink client of a PX4 stub process."""
    return start_cli_stub("--autopilot", "px4", "--speedup", "10").client


def test_upload_and_download_round_trip(px4):
    items = items_for(20)
    assert upload(px4, items) == M.MAV_MISSION_ACCEPTED
    assert [key(i) for i in download(px4)] == [key(i) for i in items]


def test_download_as_float_items(px4):
    items = items_for(3)
    assert upload(px4, items) == M.MAV_MISSION_ACCEPTED
    got = download(px4, as_float=True)
    # MISSION_ITEM carries float32 degrees: about 0.2 m of resolution at this latitude.
    assert [g.x for g in got] == pytest.approx([i.x / 1e7 for i in items], abs=5e-6)


def test_out_of_sequence_item_is_refused(px4):
    items = items_for(3)
    px4.send(M.MAVLink_mission_count_message(1, 1, 3, 0))
    assert px4.recv(REQUEST_INT).seq == 0
    px4.send(items[2])
    assert px4.recv(ACK).type == M.MAV_MISSION_INVALID_SEQUENCE


def test_unsupported_frame_is_refused(px4):
    items = items_for(3)
    items[1] = waypoint(1, HOME.lat_deg, HOME.lon_deg, frame=M.MAV_FRAME_LOCAL_NED)
    assert upload(px4, items) == M.MAV_MISSION_UNSUPPORTED_FRAME


def test_unsupported_command_is_refused(px4):
    items = items_for(2)
    items[1] = waypoint(1, HOME.lat_deg, HOME.lon_deg, command=M.MAV_CMD_DO_FLIGHTTERMINATION)
    assert upload(px4, items) == M.MAV_MISSION_UNSUPPORTED


def test_too_many_items_is_refused(px4):
    px4.send(M.MAVLink_mission_count_message(1, 1, 5000, 0))
    assert px4.recv(ACK).type == M.MAV_MISSION_NO_SPACE


def test_unanswered_request_is_repeated(px4):
    items = items_for(2)
    px4.send(M.MAVLink_mission_count_message(1, 1, 2, 0))
    assert px4.recv(REQUEST_INT).seq == 0
    assert px4.recv(REQUEST_INT, timeout_s=2.0).seq == 0  # re-requested after the item timeout
    px4.send(items[0])
    px4.send(items[0])  # a duplicate is ignored
    assert px4.recv(REQUEST_INT, condition=lambda m: m.seq == 1).seq == 1
    px4.send(items[1])
    assert px4.recv(ACK).type == M.MAV_MISSION_ACCEPTED
    px4.send(items[1])  # "our ACK was lost": the vehicle ACKs the last item again
    assert px4.recv(ACK).type == M.MAV_MISSION_ACCEPTED


def test_clear_all_empties_the_mission(px4):
    assert upload(px4, items_for(4)) == M.MAV_MISSION_ACCEPTED
    px4.send(M.MAVLink_mission_clear_all_message(1, 1, 0))
    assert px4.recv(ACK).type == M.MAV_MISSION_ACCEPTED
    assert download(px4) == []


def test_set_current_reports_mission_current(px4):
    assert upload(px4, items_for(5)) == M.MAV_MISSION_ACCEPTED
    px4.send(M.MAVLink_mission_set_current_message(1, 1, 3))
    current = px4.recv(M.MAVLink_mission_current_message, condition=lambda m: m.seq == 3)
    assert current.total == 5


def test_ardupilot_requests_with_mission_request_and_keeps_home_at_seq0(start_cli_stub):
    client = start_cli_stub("--autopilot", "ardupilot", "--speedup", "10").client
    floats = [
        M.MAVLink_mission_item_message(
            1,
            1,
            i.seq,
            i.frame,
            i.command,
            0,
            1,
            0.0,
            2.0,
            0.0,
            0.0,
            i.x / 1e7,
            i.y / 1e7,
            i.z,
            0,
        )
        for i in items_for(4)
    ]
    assert upload(client, floats, request_type=REQUEST) == M.MAV_MISSION_ACCEPTED
    got = download(client)
    assert got[0].frame == M.MAV_FRAME_GLOBAL  # home replaced item 0
    assert (got[0].x, got[0].y) == (round(HOME.lat_deg * 1e7), round(HOME.lon_deg * 1e7))
    for g, i in zip(got[1:], items_for(4)[1:], strict=True):
        assert (g.seq, g.frame, g.command, g.z) == (i.seq, i.frame, i.command, i.z)
        assert abs(g.x - i.x) <= 50
        assert abs(g.y - i.y) <= 50


def test_px4_gives_up_a_silent_upload_with_a_status_text(px4):
    """PX4 re-requests every 0.25 s and, after 5 s without a word from the client, says
    "Operation timeout" and stops asking; it sends no MISSION_ACK (MAVSDK times out)."""
    px4.send(M.MAVLink_mission_count_message(1, 1, 2, 0))
    started = time.monotonic()
    text = px4.recv(M.MAVLink_statustext_message, timeout_s=8.0,
                    condition=lambda m: "Operation timeout" in m.text)
    assert 4.5 <= time.monotonic() - started <= 7.0
    assert text.severity == M.MAV_SEVERITY_CRITICAL
    with pytest.raises(TimeoutError):
        px4.recv((REQUEST_INT, ACK), timeout_s=1.0)
    assert upload(px4, items_for(2)) == M.MAV_MISSION_ACCEPTED  # a new upload is served


def test_ardupilot_cancels_a_silent_upload(start_cli_stub):
    """ArduPilot re-requests every second and cancels after 8 s without an item."""
    client = start_cli_stub("--autopilot", "ardupilot", "--speedup", "10").client
    client.send(M.MAVLink_mission_count_message(1, 1, 2, 0))
    started = time.monotonic()
    requests = 0
    while True:
        msg = client.recv((REQUEST, ACK), timeout_s=10.0)
        if isinstance(msg, ACK):
            break
        requests += 1
    assert msg.type == M.MAV_MISSION_OPERATION_CANCELLED
    assert 7.5 <= time.monotonic() - started <= 10.0
    assert 6 <= requests <= 10


@pytest.mark.parametrize(("autopilot", "gave_up"), [
    ("px4", None), ("ardupilot", M.MAV_MISSION_OPERATION_CANCELLED)])
def test_an_abandoned_upload_is_given_up_the_autopilots_way(start_cli_stub, autopilot, gave_up):
    client = start_cli_stub("--autopilot", autopilot, "--speedup", "10",
                            "--abandon-uploads", "1").client
    request = REQUEST if autopilot == "ardupilot" else REQUEST_INT
    items = items_for(3)
    client.send(M.MAVLink_mission_count_message(1, 1, 3, 0))
    assert client.recv(request).seq == 0
    client.send(items[0])
    if gave_up is None:
        client.recv(M.MAVLink_statustext_message,
                    condition=lambda m: "Operation timeout" in m.text)
    else:
        assert client.recv(ACK).type == gave_up
    assert upload(client, items, request_type=request) == M.MAV_MISSION_ACCEPTED  # once only
