"""The vehicle: flight-mode state machine, commands, mission execution, failsafes, telemetry.

One ``Vehicle`` is driven by ``step(dt_s)`` on simulated time and ``handle(msg)`` for every
message that reaches it; it sends through the ``send`` function it is given.
"""

from __future__ import annotations

import functools
import logging
import math
from collections.abc import Callable
from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from .guidance import ALT_ACCEPT_M, go_to, land_setpoint, rtl_setpoint
from .identity import Behaviour
from .kinematics import GeoPoint, Setpoint
from .messages import BUILDERS
from .mission_execution import home_item, mission_setpoint, on_mission_changed, set_mission_current
from .mission_protocol import AMSL_FRAMES, MissionServer
from .mode_rules import arm, arm_refusal, disarm, failsafes, request_mode
from .state import VehicleConfig, VehicleState
from .telemetry import DEFAULT_RATES_HZ, TelemetryScheduler

logger = logging.getLogger(__name__)


# -- commands ---------------------------------------------------------------------------------

FORCE_DISARM_MAGIC = 21196.0
# Commands that ask for a message, and which message (REQUEST_MESSAGE names it in param1).
_REQUESTED_BY_COMMAND = {
    mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
    mavlink.MAV_CMD_GET_HOME_POSITION: mavlink.MAVLINK_MSG_ID_HOME_POSITION,
}
_REQUESTS = frozenset({mavlink.MAV_CMD_REQUEST_MESSAGE, *_REQUESTED_BY_COMMAND})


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
        msg_id = _REQUESTED_BY_COMMAND.get(cmd.command, int(cmd.params[0]))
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
    custom = v.profile.custom_mode_from_set_mode(cmd.params[1], cmd.params[2])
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
    change_mode = int(cmd.params[1]) & mavlink.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE
    guided = v.profile.mode_named(v.profile.guided_mode)
    if v.mode.behaviour is not guided.behaviour:
        if v.profile.reposition_needs_mode_flag and not change_mode:
            return mavlink.MAV_RESULT_DENIED
        v.mode = guided
    lat, lon, alt = cmd.params[4], cmd.params[5], cmd.params[6]
    relative = cmd.frame in (
        mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT,
        mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
    )
    speed = cmd.params[0] if cmd.params[0] > 0 else None
    go_to(v, lat, lon, alt, None if relative else alt, speed_m_s=speed)
    return mavlink.MAV_RESULT_ACCEPTED


def _cmd_change_speed(v: VehicleState, cmd: Command) -> int:
    if cmd.params[1] > 0:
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
    ok = set_mission_current(v, int(cmd.params[0]))
    return mavlink.MAV_RESULT_ACCEPTED if ok else mavlink.MAV_RESULT_DENIED


def _cmd_pause_continue(v: VehicleState, cmd: Command) -> int:
    if cmd.params[0] >= 0.5:
        return request_mode(v, v.profile.mode_named(v.profile.mission_mode))
    return request_mode(v, v.profile.mode_named(v.profile.hold_mode))


def _cmd_set_home(v: VehicleState, cmd: Command) -> int:
    if cmd.params[0] >= 0.5:
        v.home = v.frame.to_geo(v.body.east_m, v.body.north_m, v.body.up_m)
    else:
        v.home = GeoPoint(lat_deg=cmd.params[4], lon_deg=cmd.params[5], alt_amsl_m=cmd.params[6])
    v.telemetry.emit_now(mavlink.MAVLINK_MSG_ID_HOME_POSITION)
    return mavlink.MAV_RESULT_ACCEPTED


def _cmd_request_message(v: VehicleState, cmd: Command) -> int:
    msg_id = int(cmd.params[0])
    if not v.telemetry.knows(msg_id):
        return mavlink.MAV_RESULT_UNSUPPORTED
    if msg_id == mavlink.MAVLINK_MSG_ID_HOME_POSITION and v.home is None:
        return mavlink.MAV_RESULT_TEMPORARILY_REJECTED
    return mavlink.MAV_RESULT_ACCEPTED


def _cmd_set_message_interval(v: VehicleState, cmd: Command) -> int:
    return v.telemetry.set_interval(int(cmd.params[0]), cmd.params[1], v.t_sim_s)


def _cmd_get_message_interval(v: VehicleState, cmd: Command) -> int:
    msg_id = int(cmd.params[0])
    if not v.telemetry.knows(msg_id):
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


# -- the vehicle ------------------------------------------------------------------------------


class Vehicle(VehicleState):
    """A PX4- or ArduPilot-like multicopter behind a MAVLink link."""

    def __init__(
        self,
        config: VehicleConfig,
        *,
        mav: mavlink.MAVLink,
        send: Callable[[mavlink.MAVLink_message], None],
        time_unix_usec: Callable[[float], int],
        speedup: float = 1.0,
    ) -> None:
        profile = config.profile
        rates = DEFAULT_RATES_HZ if config.stream_rates_hz is None else config.stream_rates_hz
        super().__init__(
            config,
            mav=mav,
            send=send,
            time_unix_usec=time_unix_usec,
            mission=MissionServer(
                mav=mav,
                send=send,
                request_with_float=profile.request_with_float,
                home_item=functools.partial(home_item, self) if profile.home_at_seq0 else None,
                on_changed=functools.partial(on_mission_changed, self),
                on_set_current=functools.partial(set_mission_current, self),
                max_items=config.max_mission_items,
            ),
            telemetry=TelemetryScheduler(
                builders={
                    msg_id: functools.partial(build, self, mav)
                    for msg_id, build in BUILDERS.items()
                },
                rates_hz=rates,
                send=send,
                speedup=speedup,
                max_wall_rate_hz=config.max_stream_wall_hz,
            ),
        )
        self._handlers: dict[int, Callable[[mavlink.MAVLink_message], None]] = {
            mavlink.MAVLINK_MSG_ID_COMMAND_LONG: functools.partial(on_command_long, self),
            mavlink.MAVLINK_MSG_ID_COMMAND_INT: functools.partial(on_command_int, self),
            mavlink.MAVLINK_MSG_ID_SET_MODE: self._on_set_mode_msg,
            mavlink.MAVLINK_MSG_ID_SET_POSITION_TARGET_GLOBAL_INT: self._on_position_target,
            mavlink.MAVLINK_MSG_ID_TIMESYNC: self._on_timesync,
            mavlink.MAVLINK_MSG_ID_REQUEST_DATA_STREAM: self._on_request_data_stream,
        }
        for msg_id in self.mission.message_ids:
            self._handlers[msg_id] = self.mission.handle
        for msg_id in self.params.message_ids:
            self._handlers[msg_id] = self.params.handle
        self._ignored_ids: set[int] = set()

    # -- messages -----------------------------------------------------------------------------

    def handle(self, msg: mavlink.MAVLink_message) -> None:
        """Process one received message (ignored if addressed to another system)."""
        target = getattr(msg, "target_system", 0)
        if target not in (0, self.config.system_id):
            return
        handler = self._handlers.get(msg.get_msgId())
        if handler is not None:
            handler(msg)
        elif msg.get_msgId() not in self._ignored_ids:
            self._ignored_ids.add(msg.get_msgId())
            logger.debug("sys %d ignores %s", self.config.system_id, msg.get_type())

    def _on_set_mode_msg(self, msg: mavlink.MAVLink_message) -> None:
        custom = msg.custom_mode
        mode = self.profile.mode_for_custom(custom)
        if mode is None:
            logger.info("SET_MODE to unknown custom mode %d", custom)
            return
        request_mode(self, mode)

    def _on_position_target(self, msg: mavlink.MAVLink_message) -> None:
        # ArduPilot follows setpoints in GUIDED; PX4 only in OFFBOARD, which is not simulated.
        if self.mode.behaviour is not Behaviour.GUIDED:
            logger.info("SET_POSITION_TARGET_GLOBAL_INT ignored in %s", self.mode.name)
            return
        if msg.type_mask & 0b111:
            return  # position ignored: velocity/acceleration targets are not simulated
        alt_amsl = msg.alt if msg.coordinate_frame in AMSL_FRAMES else None
        go_to(self, msg.lat_int / 1e7, msg.lon_int / 1e7, msg.alt, alt_amsl, speed_m_s=None)

    def _on_timesync(self, msg: mavlink.MAVLink_message) -> None:
        if msg.tc1 == 0:
            self.send(self.mav.timesync_encode(int(self.t_sim_s * 1e9), msg.ts1))

    def _on_request_data_stream(self, msg: mavlink.MAVLink_message) -> None:
        # ArduPilot's legacy stream request: any stream on -> every default stream on.
        interval_us = 1e6 / msg.req_message_rate if msg.req_message_rate > 0 else 0
        for msg_id in DEFAULT_RATES_HZ:
            self.telemetry.set_interval(msg_id, interval_us if msg.start_stop else -1, self.t_sim_s)

    # -- simulation step ----------------------------------------------------------------------

    def _setpoint(self) -> Setpoint | None:
        behaviour = self.mode.behaviour
        if not self.armed:
            return None
        if behaviour is Behaviour.MISSION:
            return mission_setpoint(self)
        if behaviour is Behaviour.RTL:
            return rtl_setpoint(self)
        if behaviour is Behaviour.LAND:
            return land_setpoint(self, None)
        if (
            behaviour is Behaviour.TAKEOFF
            and self.target is not None
            and (self.body.up_m >= self.target.up_m - ALT_ACCEPT_M / 2)
        ):
            self.mode = self.profile.mode_named(self.profile.hold_mode)
        return self.target

    def step(self, dt_s: float) -> None:
        """Advance the vehicle ``dt_s`` simulated seconds and send the streams that fall due."""
        self.t_sim_s += dt_s
        self.gps.step(dt_s)
        self.battery.step(dt_s, self.armed)
        self._update_home()
        was_in_air = self.in_air
        setpoint = self._setpoint()
        self.body.step(dt_s, setpoint, self.limits)
        if self.in_air:
            self.flew_since_arming = True
            self.touchdown_at_s = None
        elif was_in_air:
            self.touchdown_at_s = self.t_sim_s
            if self.mode.behaviour in (Behaviour.LAND, Behaviour.RTL):
                self.status_text(self.profile.texts.landed)
        failsafes(self, setpoint)
        self.telemetry.run_due(self.t_sim_s)

    def _update_home(self) -> None:
        if self.home is not None:
            return
        fix = self.gps.fix(self.t_sim_s)
        if fix.has_3d_fix and self.t_sim_s >= self.config.gps.warmup_s + self.config.home_delay_s:
            self.home = self.config.home
            logger.info("sys %d home set", self.config.system_id)
            self.telemetry.emit_now(mavlink.MAVLINK_MSG_ID_HOME_POSITION)
