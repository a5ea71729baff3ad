"""The vehicle: flight-mode state machine, commands, mission execution, failsafes, telemetry.

One ``Vehicle`` is driven by ``step(dt_s)`` on simulated time and ``handle(msg)`` for every
message that reaches it; it sends through the ``send`` function it is given.
"""

from __future__ import annotations

import enum
import functools
import logging
import math
from collections.abc import Callable
from dataclasses import dataclass, field, fields

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from .identity import AutopilotProfile, Behaviour, FlightMode
from .kinematics import FlightLimits, GeoPoint, LocalFrame, PointMass, Setpoint
from .messages import BUILDERS
from .mission_protocol import AMSL_FRAMES, NAV_COMMANDS, MissionItem, MissionServer
from .params import ParamServer
from .sensors import BatteryConfig, BatteryModel, GpsConfig, GpsModel
from .telemetry import DEFAULT_RATES_HZ, TelemetryScheduler

logger = logging.getLogger(__name__)

ALT_ACCEPT_M = 1.0  # vertical acceptance for waypoints and takeoff
LAND_SLOW_BELOW_M = 10.0  # below this height the land speed applies
FORCE_DISARM_MAGIC = 21196.0
# Commands that ask for a message, and which message (REQUEST_MESSAGE names it in param1).
_REQUESTED_BY_COMMAND = {
    mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
    mavlink.MAV_CMD_GET_HOME_POSITION: mavlink.MAVLINK_MSG_ID_HOME_POSITION,
}
_REQUESTS = frozenset({mavlink.MAV_CMD_REQUEST_MESSAGE, *_REQUESTED_BY_COMMAND})


class RtlPhase(enum.Enum):
    """Return-to-launch: climb to the return altitude, fly home, land."""

    CLIMB = "climb"
    RETURN = "return"
    LAND = "land"


@dataclass(frozen=True, kw_only=True)
class VehicleConfig:
    """One simulated vehicle. Times are simulated seconds; ``home`` is WGS84 with AMSL altitude.

    ``stream_rates_hz`` replaces the default telemetry rates (simulated Hz, by message id);
    ``param_overrides`` sets autopilot parameters at boot (e.g. ``{"MPC_XY_CRUISE": 10}``).
    ``mission_check_s`` reproduces PX4 checking a new mission: for that long after an upload a
    switch to the mission mode is ACKed but not made, with a STATUSTEXT saying why.
    """

    profile: AutopilotProfile
    home: GeoPoint
    system_id: int = 1
    component_id: int = mavlink.MAV_COMP_ID_AUTOPILOT1
    gps: GpsConfig = field(default_factory=GpsConfig)
    battery: BatteryConfig = field(default_factory=BatteryConfig)
    home_delay_s: float = 1.0
    max_mission_items: int = 1000
    stream_rates_hz: dict[int, float] | None = None
    max_stream_wall_hz: float = 250.0
    param_overrides: dict[str, float] | None = None
    seed: int = 0
    mission_check_s: float = 0.0


@dataclass(frozen=True, kw_only=True)
class Command:
    """A COMMAND_LONG or COMMAND_INT, normalised: params 5/6 in degrees for COMMAND_INT in a
    global frame; ``frame`` is None for COMMAND_LONG."""

    command: int
    params: tuple[float, float, float, float, float, float, float]
    frame: int | None
    source: tuple[int, int]


@dataclass(frozen=True, kw_only=True)
class VehicleSnapshot:
    """Ground truth at one instant (for tests; MAVLink clients see the noisy GPS)."""

    t_sim_s: float
    armed: bool
    mode: str
    lat_deg: float
    lon_deg: float
    alt_rel_m: float
    ground_speed_m_s: float
    battery_pct: float
    mission_current_seq: int
    mission_reached_seq: int


class Vehicle:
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
        self.config = config
        self.profile: AutopilotProfile = config.profile
        self._mav = mav
        self._send = send
        self.time_unix_usec = time_unix_usec
        self.t_sim_s = 0.0
        self.frame = LocalFrame(config.home)
        self.body = PointMass()
        self.gps = GpsModel(config.gps, seed=config.seed)
        self.battery = BatteryModel(config.battery)
        self.armed = False
        self.mode: FlightMode = self.profile.mode_named(self.profile.boot_mode)
        self.home: GeoPoint | None = None
        self._target: Setpoint | None = None  # HOLD/GUIDED/TAKEOFF target
        self._speed_m_s: float | None = None  # DO_CHANGE_SPEED override of the cruise speed
        self._armed_at_s = 0.0
        self._flew_since_arming = False
        self._touchdown_at_s: float | None = None
        self._battery_failsafe_done = False
        self._rtl_phase = RtlPhase.CLIMB
        self._rtl_return_up_m = 0.0
        self.mission_current = 0
        self.mission_reached = -1
        self.mission_complete = False
        self._mission_climb_done = False
        self._hold_until_s: float | None = None
        self._mission_checked_at_s = 0.0
        self.params = ParamServer(
            profile=self.profile,
            mav=mav,
            send=send,
            on_changed=self._reload_limits,
            overrides=config.param_overrides,
        )
        self.limits = self._read_limits()
        self.mission = MissionServer(
            mav=mav,
            send=send,
            request_with_float=self.profile.request_with_float,
            home_item=self._home_item if self.profile.home_at_seq0 else None,
            on_changed=self._on_mission_changed,
            on_set_current=self._set_mission_current,
            max_items=config.max_mission_items,
        )
        builders = {
            msg_id: functools.partial(build, self, mav) for msg_id, build in BUILDERS.items()
        }
        rates = DEFAULT_RATES_HZ if config.stream_rates_hz is None else config.stream_rates_hz
        self.telemetry = TelemetryScheduler(
            builders=builders,
            rates_hz=rates,
            send=send,
            speedup=speedup,
            max_wall_rate_hz=config.max_stream_wall_hz,
        )
        self._handlers: dict[int, Callable[[mavlink.MAVLink_message], None]] = {
            mavlink.MAVLINK_MSG_ID_COMMAND_LONG: self._on_command_long,
            mavlink.MAVLINK_MSG_ID_COMMAND_INT: self._on_command_int,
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
        self._commands: dict[int, Callable[[Command], int]] = {
            mavlink.MAV_CMD_COMPONENT_ARM_DISARM: self._cmd_arm_disarm,
            mavlink.MAV_CMD_NAV_TAKEOFF: self._cmd_takeoff,
            mavlink.MAV_CMD_MISSION_START: self._cmd_mission_start,
            mavlink.MAV_CMD_DO_SET_MODE: self._cmd_set_mode,
            mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH: self._cmd_rtl,
            mavlink.MAV_CMD_NAV_LAND: self._cmd_land,
            mavlink.MAV_CMD_DO_REPOSITION: self._cmd_reposition,
            mavlink.MAV_CMD_DO_CHANGE_SPEED: self._cmd_change_speed,
            mavlink.MAV_CMD_DO_SET_MISSION_CURRENT: self._cmd_set_mission_current,
            mavlink.MAV_CMD_DO_PAUSE_CONTINUE: self._cmd_pause_continue,
            mavlink.MAV_CMD_DO_SET_HOME: self._cmd_set_home,
            mavlink.MAV_CMD_REQUEST_MESSAGE: self._cmd_request_message,
            mavlink.MAV_CMD_SET_MESSAGE_INTERVAL: self._cmd_set_message_interval,
            mavlink.MAV_CMD_GET_MESSAGE_INTERVAL: self._cmd_get_message_interval,
            mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: self._cmd_request_capabilities,
            mavlink.MAV_CMD_GET_HOME_POSITION: self._cmd_get_home_position,
        }

    # -- public state -------------------------------------------------------------------------

    @property
    def in_air(self) -> bool:
        """True when off the ground."""
        return not self.body.on_ground

    def snapshot(self) -> VehicleSnapshot:
        """Ground truth now."""
        geo = self.frame.to_geo(self.body.east_m, self.body.north_m, self.body.up_m)
        return VehicleSnapshot(
            t_sim_s=self.t_sim_s,
            armed=self.armed,
            mode=self.mode.name,
            lat_deg=geo.lat_deg,
            lon_deg=geo.lon_deg,
            alt_rel_m=self.body.up_m,
            ground_speed_m_s=self.body.ground_speed_m_s,
            battery_pct=self.battery.remaining_pct,
            mission_current_seq=self.mission_current,
            mission_reached_seq=self.mission_reached,
        )

    def status_text(self, text: str, severity: int = mavlink.MAV_SEVERITY_INFO) -> None:
        """Send a STATUSTEXT (truncated to the 50 characters one message holds)."""
        logger.info("sys %d: %s", self.config.system_id, text)
        self._send(self._mav.statustext_encode(severity, text[:50].encode(), 0, 0))

    # -- limits -------------------------------------------------------------------------------

    def _read_limits(self) -> FlightLimits:
        values = {}
        for f in fields(FlightLimits):
            source = self.profile.limits[f.name]
            values[f.name] = (
                source.value if source.param is None else self.params[source.param] * source.to_si
            )
        return FlightLimits(**values)

    def _reload_limits(self) -> None:
        self.limits = self._read_limits()

    @property
    def cruise_speed_m_s(self) -> float:
        """Horizontal speed for missions and repositions, m/s."""
        return self._speed_m_s if self._speed_m_s is not None else self.limits.cruise_speed_m_s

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

    def _on_command_long(self, msg: mavlink.MAVLink_message) -> None:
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
        self._run_command(Command(command=msg.command, params=params, frame=None, source=source))

    def _on_command_int(self, msg: mavlink.MAVLink_message) -> None:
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
        self._run_command(
            Command(command=msg.command, params=params, frame=msg.frame, source=source)
        )

    def _run_command(self, cmd: Command) -> None:
        handler = self._commands.get(cmd.command)
        result = mavlink.MAV_RESULT_UNSUPPORTED if handler is None else handler(cmd)
        logger.debug(
            "sys %d command %d %s -> result %d",
            self.config.system_id,
            cmd.command,
            cmd.params,
            result,
        )
        self._send(self._mav.command_ack_encode(cmd.command, result, 0, 0, *cmd.source))
        # Messages requested by command follow their ACK.
        if result == mavlink.MAV_RESULT_ACCEPTED and cmd.command in _REQUESTS:
            msg_id = _REQUESTED_BY_COMMAND.get(cmd.command, int(cmd.params[0]))
            self.telemetry.request(msg_id)

    def _on_set_mode_msg(self, msg: mavlink.MAVLink_message) -> None:
        custom = msg.custom_mode
        mode = self.profile.mode_for_custom(custom)
        if mode is None:
            logger.info("SET_MODE to unknown custom mode %d", custom)
            return
        self._request_mode(mode)

    def _on_position_target(self, msg: mavlink.MAVLink_message) -> None:
        # ArduPilot follows setpoints in GUIDED; PX4 only in OFFBOARD, which is not simulated.
        if self.mode.behaviour is not Behaviour.GUIDED:
            logger.info("SET_POSITION_TARGET_GLOBAL_INT ignored in %s", self.mode.name)
            return
        if msg.type_mask & 0b111:
            return  # position ignored: velocity/acceleration targets are not simulated
        alt_amsl = msg.alt if msg.coordinate_frame in AMSL_FRAMES else None
        self._go_to(msg.lat_int / 1e7, msg.lon_int / 1e7, msg.alt, alt_amsl, speed_m_s=None)

    def _on_timesync(self, msg: mavlink.MAVLink_message) -> None:
        if msg.tc1 == 0:
            self._send(self._mav.timesync_encode(int(self.t_sim_s * 1e9), msg.ts1))

    def _on_request_data_stream(self, msg: mavlink.MAVLink_message) -> None:
        # ArduPilot's legacy stream request: any stream on -> every default stream on.
        interval_us = 1e6 / msg.req_message_rate if msg.req_message_rate > 0 else 0
        for msg_id in DEFAULT_RATES_HZ:
            self.telemetry.set_interval(msg_id, interval_us if msg.start_stop else -1, self.t_sim_s)

    # -- commands -----------------------------------------------------------------------------

    def arm_refusal(self) -> str | None:
        """Why arming is refused now, or None."""
        texts = self.profile.texts
        if not self.gps.fix(self.t_sim_s).has_3d_fix:
            return texts.arm_no_fix
        if self.home is None:
            return texts.arm_no_home
        if self.battery.low:
            return texts.arm_battery
        if not self.mode.armable:
            return texts.arm_mode.format(mode=self.mode.name)
        return None

    def _cmd_arm_disarm(self, cmd: Command) -> int:
        if cmd.params[0] >= 0.5:
            if self.armed:
                return mavlink.MAV_RESULT_ACCEPTED
            refusal = self.arm_refusal()
            if refusal is not None:
                self.status_text(refusal, mavlink.MAV_SEVERITY_CRITICAL)
                return mavlink.MAV_RESULT_TEMPORARILY_REJECTED
            self._arm()
            return mavlink.MAV_RESULT_ACCEPTED
        if not self.armed:
            return mavlink.MAV_RESULT_ACCEPTED
        if self.in_air and cmd.params[1] != FORCE_DISARM_MAGIC:
            self.status_text("Disarming denied: not landed", mavlink.MAV_SEVERITY_CRITICAL)
            return mavlink.MAV_RESULT_DENIED
        self._disarm(self.profile.texts.disarmed_by_command)
        return mavlink.MAV_RESULT_ACCEPTED

    def _arm(self) -> None:
        self.armed = True
        self._armed_at_s = self.t_sim_s
        self._flew_since_arming = False
        self._touchdown_at_s = None
        self.status_text(self.profile.texts.armed)

    def _disarm(self, reason: str) -> None:
        self.armed = False
        self._target = None
        self.status_text(reason)

    def _cmd_takeoff(self, cmd: Command) -> int:
        if not self.armed:
            self.status_text("Takeoff denied: not armed", mavlink.MAV_SEVERITY_CRITICAL)
            return mavlink.MAV_RESULT_DENIED
        alt_param = cmd.params[6]
        if self.profile.takeoff_param7_amsl:
            alt_rel_m = self.limits.takeoff_alt_m
            if math.isfinite(alt_param) and self.home is not None:
                alt_rel_m = alt_param - self.home.alt_amsl_m
        else:
            if self.mode.behaviour is not Behaviour.GUIDED:
                text = self.profile.texts.takeoff_needs_guided.format(mode=self.mode.name)
                self.status_text(text, mavlink.MAV_SEVERITY_CRITICAL)
                return mavlink.MAV_RESULT_FAILED
            alt_rel_m = (
                alt_param
                if math.isfinite(alt_param) and alt_param > 0
                else (self.limits.takeoff_alt_m)
            )
        self._target = Setpoint(
            east_m=self.body.east_m,
            north_m=self.body.north_m,
            up_m=max(alt_rel_m, 1.0),
            speed_m_s=self.cruise_speed_m_s,
        )
        if self.profile.takeoff_mode != self.mode.name:
            self.mode = self.profile.mode_named(self.profile.takeoff_mode)
        return mavlink.MAV_RESULT_ACCEPTED

    def _cmd_mission_start(self, _cmd: Command) -> int:
        return self._request_mode(self.profile.mode_named(self.profile.mission_mode))

    def _cmd_set_mode(self, cmd: Command) -> int:
        custom = self.profile.custom_mode_from_set_mode(cmd.params[1], cmd.params[2])
        mode = self.profile.mode_for_custom(custom)
        if mode is None:
            return mavlink.MAV_RESULT_UNSUPPORTED
        return self._request_mode(mode)

    def _cmd_rtl(self, _cmd: Command) -> int:
        return self._request_mode(self.profile.mode_named(self.profile.rtl_mode))

    def _cmd_land(self, _cmd: Command) -> int:
        return self._request_mode(self.profile.mode_named(self.profile.land_mode))

    def _cmd_reposition(self, cmd: Command) -> int:
        if not (self.armed and self.in_air):
            self.status_text("Reposition denied: not flying", mavlink.MAV_SEVERITY_WARNING)
            return mavlink.MAV_RESULT_DENIED
        change_mode = int(cmd.params[1]) & mavlink.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE
        guided = self.profile.mode_named(self.profile.guided_mode)
        if self.mode.behaviour is not guided.behaviour:
            if self.profile.reposition_needs_mode_flag and not change_mode:
                return mavlink.MAV_RESULT_DENIED
            self.mode = guided
        lat, lon, alt = cmd.params[4], cmd.params[5], cmd.params[6]
        relative = cmd.frame in (
            mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT,
            mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
        )
        speed = cmd.params[0] if cmd.params[0] > 0 else None
        self._go_to(lat, lon, alt, None if relative else alt, speed_m_s=speed)
        return mavlink.MAV_RESULT_ACCEPTED

    def _go_to(
        self,
        lat_deg: float,
        lon_deg: float,
        alt_rel_m: float,
        alt_amsl_m: float | None,
        speed_m_s: float | None,
    ) -> None:
        """Fly to a point and hover; NaN (or zero) coordinates keep the current value."""
        here = self.frame.to_geo(self.body.east_m, self.body.north_m, self.body.up_m)
        lat = lat_deg if math.isfinite(lat_deg) and lat_deg != 0.0 else here.lat_deg
        lon = lon_deg if math.isfinite(lon_deg) and lon_deg != 0.0 else here.lon_deg
        if alt_amsl_m is not None and math.isfinite(alt_amsl_m):
            amsl = alt_amsl_m
        elif math.isfinite(alt_rel_m):
            amsl = self.config.home.alt_amsl_m + alt_rel_m
        else:
            amsl = here.alt_amsl_m
        east, north, up = self.frame.to_enu(lat, lon, amsl)
        self._target = Setpoint(
            east_m=east, north_m=north, up_m=up, speed_m_s=speed_m_s or self.cruise_speed_m_s
        )

    def _cmd_change_speed(self, cmd: Command) -> int:
        if cmd.params[1] > 0:
            self._speed_m_s = cmd.params[1]
            if self._target is not None:
                self._target = Setpoint(
                    east_m=self._target.east_m,
                    north_m=self._target.north_m,
                    up_m=self._target.up_m,
                    speed_m_s=cmd.params[1],
                )
        return mavlink.MAV_RESULT_ACCEPTED

    def _cmd_set_mission_current(self, cmd: Command) -> int:
        ok = self._set_mission_current(int(cmd.params[0]))
        return mavlink.MAV_RESULT_ACCEPTED if ok else mavlink.MAV_RESULT_DENIED

    def _cmd_pause_continue(self, cmd: Command) -> int:
        if cmd.params[0] >= 0.5:
            return self._request_mode(self.profile.mode_named(self.profile.mission_mode))
        return self._request_mode(self.profile.mode_named(self.profile.hold_mode))

    def _cmd_set_home(self, cmd: Command) -> int:
        if cmd.params[0] >= 0.5:
            self.home = self.frame.to_geo(self.body.east_m, self.body.north_m, self.body.up_m)
        else:
            self.home = GeoPoint(
                lat_deg=cmd.params[4], lon_deg=cmd.params[5], alt_amsl_m=cmd.params[6]
            )
        self.telemetry.emit_now(mavlink.MAVLINK_MSG_ID_HOME_POSITION)
        return mavlink.MAV_RESULT_ACCEPTED

    def _cmd_request_message(self, cmd: Command) -> int:
        msg_id = int(cmd.params[0])
        if not self.telemetry.knows(msg_id):
            return mavlink.MAV_RESULT_UNSUPPORTED
        if msg_id == mavlink.MAVLINK_MSG_ID_HOME_POSITION and self.home is None:
            return mavlink.MAV_RESULT_TEMPORARILY_REJECTED
        return mavlink.MAV_RESULT_ACCEPTED

    def _cmd_set_message_interval(self, cmd: Command) -> int:
        return self.telemetry.set_interval(int(cmd.params[0]), cmd.params[1], self.t_sim_s)

    def _cmd_get_message_interval(self, cmd: Command) -> int:
        msg_id = int(cmd.params[0])
        if not self.telemetry.knows(msg_id):
            return mavlink.MAV_RESULT_UNSUPPORTED
        self._send(self._mav.message_interval_encode(msg_id, self.telemetry.interval_us(msg_id)))
        return mavlink.MAV_RESULT_ACCEPTED

    def _cmd_request_capabilities(self, _cmd: Command) -> int:
        return mavlink.MAV_RESULT_ACCEPTED

    def _cmd_get_home_position(self, _cmd: Command) -> int:
        if self.home is None:
            return mavlink.MAV_RESULT_TEMPORARILY_REJECTED
        return mavlink.MAV_RESULT_ACCEPTED

    # -- modes --------------------------------------------------------------------------------

    def _request_mode(self, mode: FlightMode) -> int:
        """Switch mode if the vehicle can; returns the MAV_RESULT."""
        refusal = self._mode_refusal(mode)
        if refusal is not None:
            self.status_text(refusal, mavlink.MAV_SEVERITY_CRITICAL)
            return mavlink.MAV_RESULT_DENIED
        if mode.behaviour is Behaviour.MISSION and self.t_sim_s < self._mission_checked_at_s:
            # PX4 ACKs the mode command, then refuses it while it checks the new mission.
            self.status_text(self.profile.texts.mission_busy, mavlink.MAV_SEVERITY_CRITICAL)
            return mavlink.MAV_RESULT_ACCEPTED
        if mode.name != self.mode.name:
            logger.info("sys %d mode %s -> %s", self.config.system_id, self.mode.name, mode.name)
            self._enter(mode)
        return mavlink.MAV_RESULT_ACCEPTED

    def _mode_refusal(self, mode: FlightMode) -> str | None:
        texts = self.profile.texts
        if mode.behaviour is not Behaviour.HOLD and self.home is None:
            return texts.mode_no_position.format(mode=mode.name)
        if mode.behaviour is Behaviour.MISSION:
            nav = [i for i in self._flyable_items() if i.command in NAV_COMMANDS]
            if not nav:
                return texts.no_mission
            if (
                self.profile.auto_needs_takeoff_item
                and self.armed
                and not self.in_air
                and nav[0].command != mavlink.MAV_CMD_NAV_TAKEOFF
            ):
                return "Auto: Missing Takeoff Cmd"
        return None

    def _enter(self, mode: FlightMode) -> None:
        self.mode = mode
        here = Setpoint(
            east_m=self.body.east_m,
            north_m=self.body.north_m,
            up_m=self.body.up_m,
            speed_m_s=self.cruise_speed_m_s,
        )
        if mode.behaviour in (Behaviour.HOLD, Behaviour.GUIDED):
            self._target = here if self.in_air else None
        elif mode.behaviour is Behaviour.RTL:
            self._rtl_phase = RtlPhase.CLIMB
        elif mode.behaviour is Behaviour.MISSION:
            if self.mission_complete or self.mission_current >= len(self.mission.items):
                self._reset_mission_progress()
            self._mission_climb_done = self.in_air
            self._hold_until_s = None
            if self.profile.texts.mission_started is not None:
                self.status_text(self.profile.texts.mission_started)

    # -- mission ------------------------------------------------------------------------------

    def _home_item(self) -> MissionItem:
        home = self.home or self.config.home
        return MissionItem(
            seq=0,
            frame=mavlink.MAV_FRAME_GLOBAL,
            command=mavlink.MAV_CMD_NAV_WAYPOINT,
            current=0,
            autocontinue=1,
            param1=0.0,
            param2=0.0,
            param3=0.0,
            param4=0.0,
            x=round(home.lat_deg * 1e7),
            y=round(home.lon_deg * 1e7),
            z=home.alt_amsl_m,
        )

    def _first_seq(self) -> int:
        return 1 if self.profile.home_at_seq0 else 0

    def _flyable_items(self) -> tuple[MissionItem, ...]:
        return self.mission.items[self._first_seq() :]

    def _reset_mission_progress(self) -> None:
        self.mission_current = self._first_seq()
        self.mission_reached = -1
        self.mission_complete = False
        self._hold_until_s = None

    def _on_mission_changed(self, _items: tuple[MissionItem, ...]) -> None:
        self._mission_checked_at_s = self.t_sim_s + self.config.mission_check_s
        self._reset_mission_progress()
        self._speed_m_s = None
        if self.mode.behaviour is Behaviour.MISSION:
            self._enter(self.profile.mode_named(self.profile.hold_mode))
        self.telemetry.emit_now(mavlink.MAVLINK_MSG_ID_MISSION_CURRENT)

    def _set_mission_current(self, seq: int) -> bool:
        if not 0 <= seq < len(self.mission.items):
            return False
        self.mission_current = max(seq, self._first_seq())
        self.mission_complete = False
        self._hold_until_s = None
        self.telemetry.emit_now(mavlink.MAVLINK_MSG_ID_MISSION_CURRENT)
        return True

    def _item_enu(self, item: MissionItem) -> tuple[float, float, float]:
        """ENU (m about home) of a positional item; lat/lon 0 means "here"."""
        if (item.x, item.y) == (0, 0):
            east, north = self.body.east_m, self.body.north_m
        else:
            east, north, _ = self.frame.to_enu(item.lat_deg, item.lon_deg, 0.0)
        up = item.z - self.config.home.alt_amsl_m if item.alt_is_amsl else item.z
        return east, north, up

    def _next_nav_enu(self, after_seq: int) -> tuple[float, float, float] | None:
        for item in self.mission.items[after_seq + 1 :]:
            if item.command == mavlink.MAV_CMD_NAV_WAYPOINT:
                return self._item_enu(item)
            if item.command in NAV_COMMANDS:
                return None
        return None

    def _corner_speed_m_s(self, item: MissionItem, speed_m_s: float) -> float:
        """Speed to pass a fly-through waypoint: slower the sharper the next turn."""
        if item.command != mavlink.MAV_CMD_NAV_WAYPOINT or item.param1 > 0:
            return 0.0
        nxt = self._next_nav_enu(item.seq)
        if nxt is None:
            return 0.0
        here_e, here_n, _ = self._item_enu(item)
        in_e, in_n = here_e - self.body.east_m, here_n - self.body.north_m
        out_e, out_n = nxt[0] - here_e, nxt[1] - here_n
        norm = math.hypot(in_e, in_n) * math.hypot(out_e, out_n)
        if norm < 1e-6:
            return 0.0
        cos_turn = (in_e * out_e + in_n * out_n) / norm
        return speed_m_s * (1.0 + cos_turn) / 2.0

    def _mission_setpoint(self) -> Setpoint | None:
        """Setpoint for the current mission item, advancing past completed ones."""
        items = self.mission.items
        # Non-positional items complete at once; a bounded loop walks past them.
        for _ in range(len(items) + 1):
            if self.mission_complete or self.mission_current >= len(items):
                return self._mission_end()
            item = items[self.mission_current]
            setpoint = self._execute_item(item)
            if setpoint is not None:
                return setpoint
        return None

    def _mission_end(self) -> Setpoint | None:
        if not self.mission_complete:
            self.mission_complete = True
            self.status_text(self.profile.texts.mission_finished)
            self.telemetry.emit_now(mavlink.MAVLINK_MSG_ID_MISSION_CURRENT)
            self._target = Setpoint(
                east_m=self.body.east_m,
                north_m=self.body.north_m,
                up_m=self.body.up_m,
                speed_m_s=self.cruise_speed_m_s,
            )
        return self._target if self.in_air else None

    def _item_done(self, item: MissionItem) -> None:
        # A fresh position first, so a client sees where the vehicle was when it got there.
        self.telemetry.emit_now(mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT)
        self._send(self._mav.mission_item_reached_encode(item.seq))
        self.mission_reached = item.seq
        self._hold_until_s = None
        self._rtl_phase = RtlPhase.CLIMB  # a NAV_RETURN_TO_LAUNCH item starts from the top
        if item.seq + 1 < len(self.mission.items):
            self.mission_current = item.seq + 1
            self.telemetry.emit_now(mavlink.MAVLINK_MSG_ID_MISSION_CURRENT)
        else:
            self.mission_current = item.seq + 1
            self._mission_end()

    def _execute_item(self, item: MissionItem) -> Setpoint | None:
        """Setpoint for ``item``; None once it is complete (and progress has advanced)."""
        cmd = item.command
        if not self.armed:
            return None
        if not self._mission_climb_done and cmd != mavlink.MAV_CMD_NAV_TAKEOFF:
            # PX4 takes off on its own in Mission mode: climb above the first item first.
            if cmd in NAV_COMMANDS - {mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH}:
                up = max(self._item_enu(item)[2], self.limits.takeoff_alt_m)
            else:
                up = self.limits.takeoff_alt_m
            if self.body.up_m < up - ALT_ACCEPT_M:
                return Setpoint(
                    east_m=self.body.east_m,
                    north_m=self.body.north_m,
                    up_m=up,
                    speed_m_s=self.cruise_speed_m_s,
                )
            self._mission_climb_done = True
        if cmd == mavlink.MAV_CMD_DO_CHANGE_SPEED:
            if item.param2 > 0:
                self._speed_m_s = item.param2
            self._item_done(item)
            return None
        if cmd == mavlink.MAV_CMD_NAV_TAKEOFF:
            up = self._item_enu(item)[2]
            self._mission_climb_done = True
            if self.body.up_m >= up - ALT_ACCEPT_M:
                self._item_done(item)
                return None
            return Setpoint(
                east_m=self.body.east_m,
                north_m=self.body.north_m,
                up_m=up,
                speed_m_s=self.cruise_speed_m_s,
            )
        if cmd == mavlink.MAV_CMD_NAV_LAND:
            return self._land_setpoint(item)
        if cmd == mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            setpoint = self._rtl_setpoint()
            if setpoint is None:
                self._item_done(item)
            return setpoint
        if cmd in (
            mavlink.MAV_CMD_NAV_WAYPOINT,
            mavlink.MAV_CMD_NAV_LOITER_TIME,
            mavlink.MAV_CMD_NAV_LOITER_UNLIM,
        ):
            return self._waypoint_setpoint(item)
        self._item_done(item)  # accepted no-op commands (camera, gimbal, yaw)
        return None

    def _waypoint_setpoint(self, item: MissionItem) -> Setpoint | None:
        east, north, up = self._item_enu(item)
        speed = self.cruise_speed_m_s
        setpoint = Setpoint(
            east_m=east,
            north_m=north,
            up_m=up,
            speed_m_s=speed,
            exit_speed_m_s=self._corner_speed_m_s(item, speed),
        )
        if self._hold_until_s is None:
            radius = (
                item.param2
                if (item.command == mavlink.MAV_CMD_NAV_WAYPOINT and item.param2 > 0)
                else self.limits.acceptance_radius_m
            )
            arrived = (
                self.body.horizontal_distance_m(east, north) <= radius
                and abs(self.body.up_m - up) <= ALT_ACCEPT_M
            )
            if not arrived:
                return setpoint
            if item.command == mavlink.MAV_CMD_NAV_LOITER_UNLIM:
                self._hold_until_s = math.inf
            else:
                self._hold_until_s = self.t_sim_s + max(item.param1, 0.0)
        if self.t_sim_s < self._hold_until_s:
            return Setpoint(east_m=east, north_m=north, up_m=up, speed_m_s=speed)
        self._item_done(item)
        return None

    def _land_setpoint(self, item: MissionItem | None) -> Setpoint | None:
        """Fly over the landing point (item position, or here), then descend."""
        if item is not None and (item.x, item.y) != (0, 0):
            east, north, _ = self._item_enu(item)
            if self.body.horizontal_distance_m(east, north) > self.limits.acceptance_radius_m:
                return Setpoint(
                    east_m=east, north_m=north, up_m=self.body.up_m, speed_m_s=self.cruise_speed_m_s
                )
        if not self.in_air:
            if item is not None and self._touchdown_at_s is not None:
                self._item_done(item)
            return None
        return self._descend_setpoint()

    def _descend_setpoint(self) -> Setpoint:
        speed = (
            self.limits.land_speed_m_s
            if self.body.up_m < LAND_SLOW_BELOW_M
            else self.limits.descent_speed_m_s
        )
        return Setpoint(
            east_m=self.body.east_m,
            north_m=self.body.north_m,
            up_m=0.0,
            speed_m_s=0.0,
            vertical_speed_m_s=speed,
            descend_only=True,
        )

    def _rtl_setpoint(self) -> Setpoint | None:
        """Climb to the return altitude, fly home, land; None once landed."""
        rtl_up = max(self.limits.rtl_alt_m, 0.0)
        home_e, home_n, _ = (
            (0.0, 0.0, 0.0)
            if self.home is None
            else self.frame.to_enu(self.home.lat_deg, self.home.lon_deg, self.home.alt_amsl_m)
        )
        if self._rtl_phase is RtlPhase.CLIMB:
            if not self.in_air:
                return None
            if self.body.up_m >= rtl_up - ALT_ACCEPT_M or (
                self.body.horizontal_distance_m(home_e, home_n) < self.limits.acceptance_radius_m
            ):
                self._rtl_phase = RtlPhase.RETURN
                self._rtl_return_up_m = self.body.up_m  # PX4 returns at or above RTL_RETURN_ALT
            else:
                return Setpoint(
                    east_m=self.body.east_m,
                    north_m=self.body.north_m,
                    up_m=rtl_up,
                    speed_m_s=self.cruise_speed_m_s,
                )
        if self._rtl_phase is RtlPhase.RETURN:
            if self.body.horizontal_distance_m(home_e, home_n) > 0.5:
                return Setpoint(
                    east_m=home_e,
                    north_m=home_n,
                    up_m=self._rtl_return_up_m,
                    speed_m_s=self.cruise_speed_m_s,
                )
            self._rtl_phase = RtlPhase.LAND
        if not self.in_air:
            return None
        return self._descend_setpoint()

    # -- simulation step ----------------------------------------------------------------------

    def _setpoint(self) -> Setpoint | None:
        behaviour = self.mode.behaviour
        if not self.armed:
            return None
        if behaviour is Behaviour.MISSION:
            return self._mission_setpoint()
        if behaviour is Behaviour.RTL:
            return self._rtl_setpoint()
        if behaviour is Behaviour.LAND:
            return self._land_setpoint(None)
        if (
            behaviour is Behaviour.TAKEOFF
            and self._target is not None
            and (self.body.up_m >= self._target.up_m - ALT_ACCEPT_M / 2)
        ):
            self.mode = self.profile.mode_named(self.profile.hold_mode)
        return self._target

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
            self._flew_since_arming = True
            self._touchdown_at_s = None
        elif was_in_air:
            self._touchdown_at_s = self.t_sim_s
            if self.mode.behaviour in (Behaviour.LAND, Behaviour.RTL):
                self.status_text(self.profile.texts.landed)
        self._failsafes(setpoint)
        self.telemetry.run_due(self.t_sim_s)

    def _update_home(self) -> None:
        if self.home is not None:
            return
        fix = self.gps.fix(self.t_sim_s)
        if fix.has_3d_fix and self.t_sim_s >= self.config.gps.warmup_s + self.config.home_delay_s:
            self.home = self.config.home
            logger.info("sys %d home set", self.config.system_id)
            self.telemetry.emit_now(mavlink.MAVLINK_MSG_ID_HOME_POSITION)

    def _failsafes(self, setpoint: Setpoint | None) -> None:
        if not self.armed:
            return
        if self.battery.low and not self._battery_failsafe_done and self.in_air:
            self._battery_failsafe_done = True
            text = self.profile.texts.low_battery.format(voltage_v=self.battery.voltage_v)
            self.status_text(text, mavlink.MAV_SEVERITY_CRITICAL)
            if self.mode.behaviour not in (Behaviour.RTL, Behaviour.LAND):
                self._enter(self.profile.mode_named(self.profile.rtl_mode))
        if self.in_air:
            return
        climbing = setpoint is not None and not setpoint.descend_only and setpoint.up_m > 0.5
        texts = self.profile.texts
        if self._flew_since_arming and self._touchdown_at_s is not None:
            if self.t_sim_s - self._touchdown_at_s >= self.limits.disarm_after_land_s:
                self._disarm(texts.disarmed_by_landing)
        elif (
            not self._flew_since_arming
            and not climbing
            and self.t_sim_s - self._armed_at_s >= self.limits.disarm_preflight_s
        ):
            self._disarm(texts.disarmed_preflight)

    # -- what the sensors report -------------------------------------------------------------

    def reported_position(self) -> tuple[float, float, float]:
        """Latitude, longitude (deg) and AMSL altitude (m) as the GPS reports them."""
        fix = self.gps.fix(self.t_sim_s)
        geo = self.frame.to_geo(
            self.body.east_m + fix.error_east_m,
            self.body.north_m + fix.error_north_m,
            self.body.up_m,
        )
        return geo.lat_deg, geo.lon_deg, geo.alt_amsl_m

    def landed_state(self) -> int:
        if not self.in_air:
            return mavlink.MAV_LANDED_STATE_ON_GROUND
        if self.body.v_up_m_s < -0.2 and self.mode.behaviour in (Behaviour.LAND, Behaviour.RTL):
            return mavlink.MAV_LANDED_STATE_LANDING
        if self.body.v_up_m_s > 0.2 and self.body.up_m < self.limits.takeoff_alt_m:
            return mavlink.MAV_LANDED_STATE_TAKEOFF
        return mavlink.MAV_LANDED_STATE_IN_AIR
