"""The CLI (shutdown, several vehicles), identity, telemetry rates and parameters over MAVLink."""

from __future__ import annotations

import itertools
import signal

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

pytestmark = pytest.mark.sitl

M = mavlink


def command_long(command: int, *params: float):
    padded = [*params, *[0.0] * (7 - len(params))]
    return M.MAVLink_command_long_message(1, 1, command, 0, *padded)


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_cli_shuts_down_cleanly(start_cli_stub, sig):
    stub = start_cli_stub("--speedup", "10")
    stub.process.send_signal(sig)
    assert stub.process.wait(timeout=10) == 0
    assert "shutting down" in stub.log_path.read_text()


def test_cli_runs_several_vehicles(start_cli_stub):
    stub = start_cli_stub("--sysid", "11", "--autopilot", "ardupilot", "--speedup", "10", count=2)
    first, second = stub.clients
    hb1, hb2 = first.wait_vehicle(), second.wait_vehicle()
    assert (hb1.get_srcSystem(), hb2.get_srcSystem()) == (11, 12)
    assert hb1.autopilot == hb2.autopilot == M.MAV_AUTOPILOT_ARDUPILOTMEGA


@pytest.fixture
def px4(start_cli_stub):
    return start_cli_stub("--speedup", "10").client


def test_heartbeat_identifies_px4_in_hold(px4):
    hb = px4.wait_vehicle()
    assert hb.autopilot == M.MAV_AUTOPILOT_PX4
    assert hb.type == M.MAV_TYPE_QUADROTOR
    assert hb.custom_mode == (4 << 16) | (3 << 24)  # AUTO.LOITER (Hold)
    assert not hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED


def test_request_message_autopilot_version_has_capabilities(px4):
    px4.send(command_long(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION))
    ack = px4.recv(M.MAVLink_command_ack_message)
    assert (ack.command, ack.result) == (M.MAV_CMD_REQUEST_MESSAGE, M.MAV_RESULT_ACCEPTED)
    version = px4.recv(M.MAVLink_autopilot_version_message)
    for bit in (
        M.MAV_PROTOCOL_CAPABILITY_MISSION_INT,
        M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT,
        M.MAV_PROTOCOL_CAPABILITY_MAVLINK2,
        M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE,
    ):
        assert version.capabilities & bit
    assert version.flight_sw_version >> 16 == (1 << 8) | 16  # v1.16


def test_unknown_command_is_unsupported(px4):
    px4.send(command_long(M.MAV_CMD_DO_FLIGHTTERMINATION, 1))
    ack = px4.recv(M.MAVLink_command_ack_message)
    assert (ack.command, ack.result) == (M.MAV_CMD_DO_FLIGHTTERMINATION, M.MAV_RESULT_UNSUPPORTED)


def test_set_message_interval_changes_the_rate(px4):
    gpi = M.MAVLink_global_position_int_message
    interval_us = 500_000  # 2 Hz of simulated time
    px4.send(
        command_long(
            M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, interval_us
        )
    )
    ack = px4.recv(M.MAVLink_command_ack_message)
    assert ack.result == M.MAV_RESULT_ACCEPTED
    px4.recv(gpi)  # the first one at the new rate may still be an old one
    stamps_ms = [px4.recv(gpi).time_boot_ms for _ in range(5)]
    gaps_ms = [b - a for a, b in itertools.pairwise(stamps_ms)]
    assert all(abs(gap - interval_us / 1000) <= 50 for gap in gaps_ms), gaps_ms
    px4.send(command_long(M.MAV_CMD_GET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT))
    assert px4.recv(M.MAVLink_message_interval_message).interval_us == interval_us


def test_params_read_and_set(px4):
    px4.send(M.MAVLink_param_request_read_message(1, 1, b"MPC_XY_CRUISE", -1))
    value = px4.recv(
        M.MAVLink_param_value_message, condition=lambda m: m.param_id == "MPC_XY_CRUISE"
    )
    assert value.param_value == pytest.approx(5.0)
    px4.send(M.MAVLink_param_set_message(1, 1, b"MPC_XY_CRUISE", 8.0, M.MAV_PARAM_TYPE_REAL32))
    value = px4.recv(
        M.MAVLink_param_value_message, condition=lambda m: m.param_id == "MPC_XY_CRUISE"
    )
    assert value.param_value == pytest.approx(8.0)
    px4.send(M.MAVLink_param_request_list_message(1, 1))
    first = px4.recv(M.MAVLink_param_value_message, condition=lambda m: m.param_index == 0)
    assert first.param_count > 5


def test_arm_refused_with_statustext_until_gps_fix(start_cli_stub):
    client = start_cli_stub("--speedup", "1", "--gps-warmup-s", "60").client
    raw = client.recv(M.MAVLink_gps_raw_int_message)
    assert raw.fix_type < M.GPS_FIX_TYPE_3D_FIX
    client.send(command_long(M.MAV_CMD_COMPONENT_ARM_DISARM, 1))
    text = client.recv(M.MAVLink_statustext_message)  # the reason comes before the ACK
    ack = client.recv(M.MAVLink_command_ack_message)
    assert ack.result == M.MAV_RESULT_TEMPORARILY_REJECTED
    assert "GPS" in text.text


def test_quiet_streams_start_on_request(start_cli_stub):
    gpi = M.MAVLink_global_position_int_message
    client = start_cli_stub("--autopilot", "ardupilot", "--quiet-streams", "--speedup", "10").client
    with pytest.raises(TimeoutError):
        client.recv(gpi, timeout_s=1.0)
    client.send(
        command_long(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 100_000)
    )
    assert client.recv(M.MAVLink_command_ack_message).result == M.MAV_RESULT_ACCEPTED
    client.recv(gpi, timeout_s=2.0)


def test_link_outage_window_silences_the_vehicle(start_cli_stub):
    # At 10x, simulated seconds 10..30 are wall seconds 1..3 after boot.
    hb = M.MAVLink_heartbeat_message
    client = start_cli_stub("--speedup", "10", "--outage", "10,20").client
    before = client.recv(M.MAVLink_system_time_message).time_boot_ms
    assert before < 10_000
    after = client.recv(
        M.MAVLink_system_time_message,
        timeout_s=6.0,
        condition=lambda m: m.time_boot_ms >= 10_000,
    ).time_boot_ms
    assert after >= 30_000  # nothing from inside the window got through
    client.recv(hb, timeout_s=2.0)
