"""COMMAND_LONG and COMMAND_INT: each command's handler, and the COMMAND_ACK that answers it
(messages a command asks for follow their ACK).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from .guidance import go_to
from .identity import Behaviour
from .kinematics import GeoPoint, Setpoint
from .mission_execution import set_mission_current
from .mode_rules import arm, arm_refusal, disarm, request_mode
from .state import VehicleState

logger = logging.getLogger(__name__)

FORCE_DISARM_MAGIC = 21196.0
# Commands that ask for a message, and which message (REQUEST_MESSAGE names it in param1).
_REQUESTED_BY_COMMAND = {
    mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
    mavlink.MAV_CMD_GET_HOME_POSITION: mavlink.MAVLINK_MSG_ID_HOME_POSITION,
}
_REQUESTS = frozenset({mavlink.MAV_CMD_REQUEST_MESSAGE, *_REQUESTED_BY_COMMAND})
INT32_MIN, INT32_MAX = -(2**31), 2**31 - 1


def whole(value: float) -> int | None:
    """A float parameter that carries an integer (a message id, a mission seq, a mode), or None
    if it is not a finite number in int32 range: such a command is refused, as a real
    autopilot's cast would give it no meaning."""
    if not math.isfinite(value) or not INT32_MIN <= value <= INT32_MAX:
        return None
    return int(value)


@dataclass(frozen=True, kw_only=True)
class Command:
    """A COMMAND_LONG or COMMAND_INT, normalised: params 5/6 in degrees for COMMAND_INT in a
    global frame; ``frame`` is None for COMMAND_LONG."""

    command: int
    params: tuple[float, float, float, float, float, float, float]
    frame: int | None
    source: tuple[int, int]


def on_command_long(v: VehicleState, msg: mavlink.MAVLink_message) -> None:
    """Run a COMMAND_LONG and answer it with COMMAND_ACK."""
    params = (
        msg.param1,
        msg.param2,
        msg.param3,
        msg.param4,
        msg.param5,
        msg.param6,
        msg.param7,
    )
    source = (msg.get_srcSystem(), msg.get_srcComponent())
    _run_command(v, Command(command=msg.command, params=params, frame=None, source=source))


def on_command_int(v: VehicleState, msg: mavlink.MAVLink_message) -> None:
    """Run a COMMAND_INT (x, y in degE7 in global frames) and answer it with COMMAND_ACK."""
    scale = 1e-7 if msg.frame in (0, 3, 5, 6, 10, 11) else 1.0
    params = (
        msg.param1,
        msg.param2,
        msg.param3,
        msg.param4,
        msg.x * scale,
        msg.y * scale,
        msg.z,
    )
    source = (msg.get_srcSystem(), msg.get_srcComponent())
    _run_command(v, Command(command=msg.command, params=params, frame=msg.frame, source=source))


def _run_command(v: VehicleState, cmd: Command) -> None:
    handler = _COMMANDS.get(cmd.command)
    result = mavlink.MAV_RESULT_UNSUPPORTED if handler is None else handler(v, cmd)
    logger.debug(
        "sys %d command %d %s -> result %d",
        v.config.system_id,
        cmd.command,
        cmd.params,
        result,
    )
    v.send(v.mav.command_ack_encode(cmd.command, result, 0, 0, *cmd.source))
    # Messages requested by command follow their ACK.
    if result == mavlink.MAV_RESULT_ACCEPTED and cmd.command in _REQUESTS:
        msg_id = _REQUESTED_BY_COMMAND.get(cmd.command, whole(cmd.params[0]))
        if msg_id is not None:
            v.telemetry.request(msg_id)


def _cmd_arm_disarm(v: VehicleState, cmd: Command) -> int:
    if cmd.params[0] >= 0.5:
        if v.armed:
            return mavlink.MAV_RESULT_ACCEPTED
        refusal = arm_refusal(v)
        if refusal is not None:
            v.status_text(refusal, mavlink.MAV_SEVERITY_CRITICAL)
            return mavlink.MAV_RESULT_TEMPORARILY_REJECTED
        arm(v)
        return mavlink.MAV_RESULT_ACCEPTED
    if not v.armed:
        return mavlink.MAV_RESULT_ACCEPTED
    if v.in_air and cmd.params[1] != FORCE_DISARM_MAGIC:
        v.status_text("Disarming denied: not landed", mavlink.MAV_SEVERITY_CRITICAL)
        return mavlink.MAV_RESULT_DENIED
    disarm(v, v.profile.texts.disarmed_by_command)
    return mavlink.MAV_RESULT_ACCEPTED


def _cmd_takeoff(v: VehicleState, cmd: Command) -> int:
    if not v.armed:
        v.status_text("Takeoff denied: not armed", mavlink.MAV_SEVERITY_CRITICAL)
        return mavlink.MAV_RESULT_DENIED
    alt_param = cmd.params[6]
    if v.profile.takeoff_param7_amsl:
        alt_rel_m = v.limits.takeoff_alt_m
        if math.isfinite(alt_param) and v.home is not None:
            alt_rel_m = alt_param - v.home.alt_amsl_m
    else:
        if v.mode.behaviour is not Behaviour.GUIDED:
            text = v.profile.texts.takeoff_needs_guided.format(mode=v.mode.name)
            v.status_text(text, mavlink.MAV_SEVERITY_CRITICAL)
            return mavlink.MAV_RESULT_FAILED
        alt_rel_m = (
            alt_param if math.isfinite(alt_param) and alt_param > 0 else (v.limits.takeoff_alt_m)
        )
    v.target = Setpoint(
        east_m=v.body.east_m,
        north_m=v.body.north_m,
        up_m=max(alt_rel_m, 1.0),
        speed_m_s=v.cruise_speed_m_s,
    )
    if v.profile.takeoff_mode != v.mode.name:
        v.mode = v.profile.mode_named(v.profile.takeoff_mode)
    return mavlink.MAV_RESULT_ACCEPTED


def _cmd_mission_start(v: VehicleState, _cmd: Command) -> int:
    return request_mode(v, v.profile.mode_named(v.profile.mission_mode))


def _cmd_set_mode(v: VehicleState, cmd: Command) -> int:
    main_mode, sub_mode = whole(cmd.params[1]), whole(cmd.params[2])
    if main_mode is None or sub_mode is None:
        return mavlink.MAV_RESULT_DENIED
    custom = v.profile.custom_mode_from_set_mode(main_mode, sub_mode)
    mode = v.profile.mode_for_custom(custom)
    if mode is None:
        return mavlink.MAV_RESULT_UNSUPPORTED
    return request_mode(v, mode)


def _cmd_rtl(v: VehicleState, _cmd: Command) -> int:
    return request_mode(v, v.profile.mode_named(v.profile.rtl_mode))


def _cmd_land(v: VehicleState, _cmd: Command) -> int:
    return request_mode(v, v.profile.mode_named(v.profile.land_mode))


def _cmd_reposition(v: VehicleState, cmd: Command) -> int:
    if not (v.armed and v.in_air):
        v.status_text("Reposition denied: not flying", mavlink.MAV_SEVERITY_WARNING)
        return mavlink.MAV_RESULT_DENIED
    flags, lat, lon, alt = whole(cmd.params[1]), cmd.params[4], cmd.params[5], cmd.params[6]
    if flags is None or not all(math.isfinite(x) for x in (lat, lon, alt)):
        return mavlink.MAV_RESULT_DENIED  # PX4's "keep the current position" is not simulated
    change_mode = flags & mavlink.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE
    guided = v.profile.mode_named(v.profile.guided_mode)
    if v.mode.behaviour is not guided.behaviour:
        if v.profile.reposition_needs_mode_flag and not change_mode:
            return mavlink.MAV_RESULT_DENIED
        v.mode = guided
    relative = cmd.frame in (
        mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT,
        mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
    )
    speed = cmd.params[0] if math.isfinite(cmd.params[0]) and cmd.params[0] > 0 else None
    go_to(v, lat, lon, alt, None if relative else alt, speed_m_s=speed)
    return mavlink.MAV_RESULT_ACCEPTED


def _cmd_change_speed(v: VehicleState, cmd: Command) -> int:
    if math.isfinite(cmd.params[1]) and cmd.params[1] > 0:
        v.speed_override_m_s = cmd.params[1]
        if v.target is not None:
            v.target = Setpoint(
                east_m=v.target.east_m,
                north_m=v.target.north_m,
                up_m=v.target.up_m,
                speed_m_s=cmd.params[1],
            )
    return mavlink.MAV_RESULT_ACCEPTED


def _cmd_set_mission_current(v: VehicleState, cmd: Command) -> int:
    seq = whole(cmd.params[0])
    ok = seq is not None and set_mission_current(v, seq)
    return mavlink.MAV_RESULT_ACCEPTED if ok else mavlink.MAV_RESULT_DENIED


def _cmd_pause_continue(v: VehicleState, cmd: Command) -> int:
    if cmd.params[0] >= 0.5:
        return request_mode(v, v.profile.mode_named(v.profile.mission_mode))
    return request_mode(v, v.profile.mode_named(v.profile.hold_mode))


def _cmd_set_home(v: VehicleState, cmd: Command) -> int:
    if cmd.params[0] >= 0.5:
        v.home = v.reported_geo(v.body.east_m, v.body.north_m, v.body.up_m)
    else:
        lat, lon, alt = cmd.params[4], cmd.params[5], cmd.params[6]
        if not (all(math.isfinite(x) for x in (lat, lon, alt))
                and abs(lat) <= 90.0 and abs(lon) <= 180.0):
            return mavlink.MAV_RESULT_DENIED  # no position (PX4 denies it too)
        v.home = GeoPoint(lat_deg=lat, lon_deg=lon, alt_amsl_m=alt)
    v.telemetry.emit_now(mavlink.MAVLINK_MSG_ID_HOME_POSITION)
    return mavlink.MAV_RESULT_ACCEPTED


def _cmd_request_message(v: VehicleState, cmd: Command) -> int:
    msg_id = whole(cmd.params[0])
    if msg_id is None or not v.telemetry.knows(msg_id):
        return mavlink.MAV_RESULT_UNSUPPORTED
    if msg_id == mavlink.MAVLINK_MSG_ID_HOME_POSITION and v.home is None:
        return mavlink.MAV_RESULT_TEMPORARILY_REJECTED
    return mavlink.MAV_RESULT_ACCEPTED


def _cmd_set_message_interval(v: VehicleState, cmd: Command) -> int:
    msg_id, interval_us = whole(cmd.params[0]), cmd.params[1]
    if msg_id is None or not math.isfinite(interval_us):
        return mavlink.MAV_RESULT_DENIED
    return v.telemetry.set_interval(msg_id, interval_us, v.t_sim_s)


def _cmd_get_message_interval(v: VehicleState, cmd: Command) -> int:
    msg_id = whole(cmd.params[0])
    if msg_id is None or not v.telemetry.knows(msg_id):
        return mavlink.MAV_RESULT_UNSUPPORTED
    v.send(v.mav.message_interval_encode(msg_id, v.telemetry.interval_us(msg_id)))
    return mavlink.MAV_RESULT_ACCEPTED


def _cmd_request_capabilities(_v: VehicleState, _cmd: Command) -> int:
    return mavlink.MAV_RESULT_ACCEPTED


def _cmd_get_home_position(v: VehicleState, _cmd: Command) -> int:
    if v.home is None:
        return mavlink.MAV_RESULT_TEMPORARILY_REJECTED
    return mavlink.MAV_RESULT_ACCEPTED


_COMMANDS: dict[int, Callable[[VehicleState, Command], int]] = {
    mavlink.MAV_CMD_COMPONENT_ARM_DISARM: _cmd_arm_disarm,
    mavlink.MAV_CMD_NAV_TAKEOFF: _cmd_takeoff,
    mavlink.MAV_CMD_MISSION_START: _cmd_mission_start,
    mavlink.MAV_CMD_DO_SET_MODE: _cmd_set_mode,
    mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH: _cmd_rtl,
    mavlink.MAV_CMD_NAV_LAND: _cmd_land,
    mavlink.MAV_CMD_DO_REPOSITION: _cmd_reposition,
    mavlink.MAV_CMD_DO_CHANGE_SPEED: _cmd_change_speed,
    mavlink.MAV_CMD_DO_SET_MISSION_CURRENT: _cmd_set_mission_current,
    mavlink.MAV_CMD_DO_PAUSE_CONTINUE: _cmd_pause_continue,
    mavlink.MAV_CMD_DO_SET_HOME: _cmd_set_home,
    mavlink.MAV_CMD_REQUEST_MESSAGE: _cmd_request_message,
    mavlink.MAV_CMD_SET_MESSAGE_INTERVAL: _cmd_set_message_interval,
    mavlink.MAV_CMD_GET_MESSAGE_INTERVAL: _cmd_get_message_interval,
    mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: _cmd_request_capabilities,
    mavlink.MAV_CMD_GET_HOME_POSITION: _cmd_get_home_position,
}
