"""Who the vehicle claims to be: PX4 or ArduPilot Copter modes, capabilities and parameters."""

from __future__ import annotations

import enum
from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from .altitude import AltitudeErrors
from .mission_protocol import ARDUPILOT_UPLOAD, PX4_UPLOAD, UploadTimeouts


class Behaviour(enum.Enum):
    """What the simulated vehicle does in a flight mode, independent of the autopilot."""

    HOLD = "hold"  # hover at the hold point (or sit on the ground)
    GUIDED = "guided"  # fly to the guided target and hover there
    TAKEOFF = "takeoff"  # climb vertically to the takeoff altitude, then the profile's hold mode
    MISSION = "mission"  # fly the uploaded mission
    RTL = "rtl"  # climb to the return altitude, fly home, land, disarm
    LAND = "land"  # descend here, land, disarm


@dataclass(frozen=True, kw_only=True)
class FlightMode:
    """One autopilot flight mode as it appears in HEARTBEAT.custom_mode; ``label`` is what the
    autopilot's status texts call it (None: its name)."""

    name: str
    custom_mode: int
    behaviour: Behaviour
    armable: bool
    label: str | None = None

    @property
    def text_name(self) -> str:
        """The mode's name in status texts."""
        return self.label or self.name


@dataclass(frozen=True, kw_only=True)
class ParamSpec:
    """One parameter: name (16 chars max), default value, and MAV_PARAM_TYPE."""

    name: str
    default: float
    param_type: int = mavlink.MAV_PARAM_TYPE_REAL32


@dataclass(frozen=True, kw_only=True)
class LimitParam:
    """Where a flight limit comes from: ``param`` times ``to_si``, or the constant ``value`` when
    the autopilot has no such parameter."""

    param: str | None = None
    to_si: float = 1.0
    value: float = 0.0


@dataclass(frozen=True, kw_only=True)
class StatusTexts:
    """The STATUSTEXT wording of one autopilot (``{mode}`` and ``{voltage_v}`` are filled in)."""

    armed: str
    disarmed_by_command: str
    disarmed_by_landing: str
    disarmed_preflight: str
    landed: str
    mission_started: str | None
    mission_finished: str
    arm_no_fix: str
    arm_no_home: str
    arm_battery: str
    arm_mode: str
    mode_no_position: str
    no_mission: str
    mission_busy: str
    takeoff_needs_guided: str
    low_battery: str


@dataclass(frozen=True, kw_only=True)
class AutopilotProfile:
    """Everything that differs between the PX4 and the ArduPilot Copter personality."""

    name: str
    mav_autopilot: int
    modes: tuple[FlightMode, ...]
    boot_mode: str
    hold_mode: str  # where TAKEOFF ends and a finished mission or a reposition leaves the vehicle
    mission_mode: str
    rtl_mode: str
    land_mode: str
    takeoff_mode: str
    guided_mode: str  # the mode DO_REPOSITION switches to (when the flag allows)
    home_at_seq0: bool  # ArduPilot keeps home as mission item 0
    auto_needs_takeoff_item: bool  # ArduPilot refuses AUTO on the ground without NAV_TAKEOFF
    takeoff_param7_amsl: bool  # PX4 NAV_TAKEOFF param7 is AMSL, ArduPilot's is relative
    reposition_needs_mode_flag: bool  # ArduPilot repositions outside GUIDED only on request
    hold_after_mission: bool  # PX4 holds when a mission ends; Copter loiters on in AUTO
    global_position_before_fix: bool  # ArduPilot sends lat = lon = 0 before its GPS is ready
    request_with_float: bool  # ArduPilot requests upload items with MISSION_REQUEST
    upload_timeouts: UploadTimeouts
    gps_warmup_s: float  # simulated s from boot to the 3D fix (home follows 1 s later)
    announces_progress_at_once: bool  # MISSION_CURRENT as progress changes (PX4: on its stream)
    stream_jitter_s: dict[int, float]  # most a stream's interval is lengthened (telemetry.py)
    stream_followers: dict[int, tuple[int, ...]]  # sent right after a streamed message
    altitude: AltitudeErrors
    capabilities: int
    flight_sw_version: int
    params: tuple[ParamSpec, ...]
    limits: dict[str, LimitParam]
    texts: StatusTexts

    def mode_named(self, name: str) -> FlightMode:
        """The mode called ``name`` (KeyError if the profile has none)."""
        for mode in self.modes:
            if mode.name == name:
                return mode
        raise KeyError(name)

    def mode_for_custom(self, custom_mode: int) -> FlightMode | None:
        """The mode whose HEARTBEAT.custom_mode is ``custom_mode``, or None."""
        for mode in self.modes:
            if mode.custom_mode == custom_mode:
                return mode
        return None

    def custom_mode_from_set_mode(self, main_mode: float, sub_mode: float) -> int:
        """custom_mode requested by MAV_CMD_DO_SET_MODE param2/param3 (or SET_MODE)."""
        if self.mav_autopilot == mavlink.MAV_AUTOPILOT_PX4:
            return _px4_custom(int(main_mode), int(sub_mode))
        return int(main_mode)


def _px4_custom(main_mode: int, sub_mode: int = 0) -> int:
    # PX4 packs main mode into bits 16..23 and the AUTO sub mode into bits 24..31.
    return (main_mode << 16) | (sub_mode << 24)


def _sw_version(major: int, minor: int, patch: int, release_type: int) -> int:
    # AUTOPILOT_VERSION.flight_sw_version: major, minor, patch, FIRMWARE_VERSION_TYPE bytes.
    return (major << 24) | (minor << 16) | (patch << 8) | release_type


_COMMON_CAPS = (
    mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT
    | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
    | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
    | mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT
    | mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
)

TRAJECTORY_ACCEL_FRACTION = 0.45
TURN_ACCEL_FRACTION = 0.6
"""The accelerations a speed change along the path and a turn are flown with, as fractions of
the acceleration limit (MPC_ACC_HOR, WPNAV_ACCEL): 1.35 and 1.8 m/s^2 at PX4's default 3.
Fit to PX4 v1.16 SIH flying the paper survey (docs/sitl_stub.md), whose jerk-limited trajectory
averages about that: 5-6 m/s 10 m after a standstill, 2 m/s through a 90-degree corner with
1.5 m of overshoot, about 6 m/s on a 30 m leg between two such corners. ArduPilot's S-curves
(WPNAV_JERK) are assumed alike."""

PX4_GPS_WARMUP_S = 5.0
"""PX4 v1.16 SIH reports global position, home and armable about 7 s after a cold start: the
fix here, home 1 s later (VehicleConfig.home_delay_s)."""

PX4_ALTITUDE = AltitudeErrors(home_offset_m=(-0.5, -0.14), hold_bias_m=0.03, hold_sigma_m=0.12,
                              hold_tau_s=10.0)
"""PX4 v1.16 SIH, started with home at 0 m AMSL, reported home at -0.14 to -0.5 m (boot to
boot) and held the relative altitude with a median error of -0.01 to +0.03 m, 0.1 m standard
deviation along a leg and a slow wander of +-0.2 m (docs/sitl_stub.md)."""

ARDUPILOT_ALTITUDE = AltitudeErrors(home_offset_m=(0.0, 0.0), hold_bias_m=0.05, hold_sigma_m=0.07,
                                    hold_tau_s=10.0)
"""An assumption, not a measurement: ArduCopter reports home at the configured altitude and
holds height within about +-0.1-0.2 m."""

_H = Behaviour.HOLD
PX4 = AutopilotProfile(
    name="px4",
    mav_autopilot=mavlink.MAV_AUTOPILOT_PX4,
    modes=(
        FlightMode(name="MANUAL", custom_mode=_px4_custom(1), behaviour=_H, armable=True),
        FlightMode(name="ALTCTL", custom_mode=_px4_custom(2), behaviour=_H, armable=True),
        FlightMode(name="POSCTL", custom_mode=_px4_custom(3), behaviour=_H, armable=True),
        FlightMode(name="STABILIZED", custom_mode=_px4_custom(7), behaviour=_H, armable=True),
        FlightMode(name="AUTO.READY", custom_mode=_px4_custom(4, 1), behaviour=_H, armable=True),
        FlightMode(
            name="AUTO.TAKEOFF",
            label="Takeoff",
            custom_mode=_px4_custom(4, 2),
            behaviour=Behaviour.TAKEOFF,
            armable=True,
        ),
        FlightMode(name="AUTO.LOITER", custom_mode=_px4_custom(4, 3), behaviour=_H, armable=True),
        FlightMode(
            name="AUTO.MISSION",
            label="Mission",
            custom_mode=_px4_custom(4, 4),
            behaviour=Behaviour.MISSION,
            armable=True,
        ),
        FlightMode(
            name="AUTO.RTL",
            label="Return",
            custom_mode=_px4_custom(4, 5),
            behaviour=Behaviour.RTL,
            armable=False,
        ),
        FlightMode(
            name="AUTO.LAND",
            label="Land",
            custom_mode=_px4_custom(4, 6),
            behaviour=Behaviour.LAND,
            armable=False,
        ),
    ),
    boot_mode="AUTO.LOITER",
    hold_mode="AUTO.LOITER",
    mission_mode="AUTO.MISSION",
    rtl_mode="AUTO.RTL",
    land_mode="AUTO.LAND",
    takeoff_mode="AUTO.TAKEOFF",
    guided_mode="AUTO.LOITER",
    home_at_seq0=False,
    auto_needs_takeoff_item=False,
    takeoff_param7_amsl=True,
    reposition_needs_mode_flag=False,
    hold_after_mission=True,
    global_position_before_fix=False,
    request_with_float=False,
    upload_timeouts=PX4_UPLOAD,
    gps_warmup_s=PX4_GPS_WARMUP_S,
    announces_progress_at_once=False,
    stream_jitter_s={mavlink.MAVLINK_MSG_ID_MISSION_CURRENT: 0.09},  # measured 1.0-1.09 s
    # PX4 repeats the last item reached with each MISSION_CURRENT
    stream_followers={
        mavlink.MAVLINK_MSG_ID_MISSION_CURRENT: (mavlink.MAVLINK_MSG_ID_MISSION_ITEM_REACHED,)
    },
    altitude=PX4_ALTITUDE,
    capabilities=_COMMON_CAPS | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE,
    flight_sw_version=_sw_version(1, 16, 0, mavlink.FIRMWARE_VERSION_TYPE_OFFICIAL),
    params=(
        ParamSpec(name="MPC_XY_CRUISE", default=5.0),
        ParamSpec(name="MPC_XY_VEL_MAX", default=12.0),
        ParamSpec(name="MPC_Z_VEL_MAX_UP", default=3.0),
        ParamSpec(name="MPC_Z_VEL_MAX_DN", default=1.5),
        ParamSpec(name="MPC_ACC_HOR", default=3.0),
        ParamSpec(name="MPC_LAND_SPEED", default=0.7),
        ParamSpec(name="MIS_TAKEOFF_ALT", default=2.5),
        ParamSpec(name="RTL_RETURN_ALT", default=30.0),
        ParamSpec(name="NAV_ACC_RAD", default=2.0),
        ParamSpec(name="COM_DISARM_LAND", default=2.0),
        ParamSpec(name="COM_DISARM_PRFLT", default=10.0),
        ParamSpec(name="MAV_SYS_ID", default=1, param_type=mavlink.MAV_PARAM_TYPE_INT32),
    ),
    limits={
        "cruise_speed_m_s": LimitParam(param="MPC_XY_CRUISE"),
        "max_speed_m_s": LimitParam(param="MPC_XY_VEL_MAX"),
        "climb_speed_m_s": LimitParam(param="MPC_Z_VEL_MAX_UP"),
        "descent_speed_m_s": LimitParam(param="MPC_Z_VEL_MAX_DN"),
        "accel_m_s2": LimitParam(param="MPC_ACC_HOR"),
        "trajectory_accel_m_s2": LimitParam(param="MPC_ACC_HOR", to_si=TRAJECTORY_ACCEL_FRACTION),
        "turn_accel_m_s2": LimitParam(param="MPC_ACC_HOR", to_si=TURN_ACCEL_FRACTION),
        "land_speed_m_s": LimitParam(param="MPC_LAND_SPEED"),
        "takeoff_alt_m": LimitParam(param="MIS_TAKEOFF_ALT"),
        "rtl_alt_m": LimitParam(param="RTL_RETURN_ALT"),
        "acceptance_radius_m": LimitParam(param="NAV_ACC_RAD"),
        "disarm_after_land_s": LimitParam(param="COM_DISARM_LAND"),
        "disarm_preflight_s": LimitParam(param="COM_DISARM_PRFLT"),
    },
    texts=StatusTexts(
        armed="Armed by external command",
        disarmed_by_command="Disarmed by external command",
        disarmed_by_landing="Disarmed by landing",
        disarmed_preflight="Disarmed by auto preflight disarming",
        landed="Landing detected",
        mission_started="Executing Mission",
        mission_finished="Mission finished, loitering",
        arm_no_fix="Arming denied: GPS fix not ready",
        arm_no_home="Arming denied: home position not set",
        arm_battery="Arming denied: battery low",
        arm_mode="Arming denied: not possible in {mode}",
        mode_no_position="Switching to {mode} is currently not available",
        no_mission="Mission rejected: no mission",
        mission_busy="Switching to Mission is currently not available",
        takeoff_needs_guided="Takeoff denied: not possible in {mode}",
        low_battery="Low battery level! Returning to launch",
    ),
)


def _copter(name: str, number: int, behaviour: Behaviour, armable: bool) -> FlightMode:
    return FlightMode(name=name, custom_mode=number, behaviour=behaviour, armable=armable)


ARDUPILOT = AutopilotProfile(
    name="ardupilot",
    mav_autopilot=mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA,
    modes=(
        _copter("STABILIZE", mavlink.COPTER_MODE_STABILIZE, _H, True),
        _copter("ALT_HOLD", mavlink.COPTER_MODE_ALT_HOLD, _H, True),
        _copter("AUTO", mavlink.COPTER_MODE_AUTO, Behaviour.MISSION, False),
        _copter("GUIDED", mavlink.COPTER_MODE_GUIDED, Behaviour.GUIDED, True),
        _copter("LOITER", mavlink.COPTER_MODE_LOITER, _H, True),
        _copter("RTL", mavlink.COPTER_MODE_RTL, Behaviour.RTL, False),
        _copter("LAND", mavlink.COPTER_MODE_LAND, Behaviour.LAND, False),
        _copter("POSHOLD", mavlink.COPTER_MODE_POSHOLD, _H, True),
        _copter("BRAKE", mavlink.COPTER_MODE_BRAKE, _H, False),
        _copter("SMART_RTL", mavlink.COPTER_MODE_SMART_RTL, Behaviour.RTL, False),
    ),
    boot_mode="STABILIZE",
    hold_mode="GUIDED",
    mission_mode="AUTO",
    rtl_mode="RTL",
    land_mode="LAND",
    takeoff_mode="GUIDED",
    guided_mode="GUIDED",
    home_at_seq0=True,
    auto_needs_takeoff_item=True,
    takeoff_param7_amsl=False,
    reposition_needs_mode_flag=True,
    hold_after_mission=False,
    global_position_before_fix=True,
    request_with_float=True,
    upload_timeouts=ARDUPILOT_UPLOAD,
    gps_warmup_s=3.0,
    announces_progress_at_once=True,
    stream_jitter_s={},
    stream_followers={},
    altitude=ARDUPILOT_ALTITUDE,
    capabilities=_COMMON_CAPS
    | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST
    | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE
    | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY,
    flight_sw_version=_sw_version(4, 7, 0, mavlink.FIRMWARE_VERSION_TYPE_DEV),
    params=(
        ParamSpec(name="WPNAV_SPEED", default=1000.0),
        ParamSpec(name="WPNAV_SPEED_UP", default=250.0),
        ParamSpec(name="WPNAV_SPEED_DN", default=150.0),
        ParamSpec(name="WPNAV_ACCEL", default=250.0),
        ParamSpec(name="WPNAV_RADIUS", default=200.0),
        ParamSpec(name="LAND_SPEED", default=50.0),
        ParamSpec(name="PILOT_TKOFF_ALT", default=250.0),
        ParamSpec(name="RTL_ALT", default=1500.0),
        ParamSpec(name="DISARM_DELAY", default=10.0),
        ParamSpec(name="SYSID_THISMAV", default=1.0),
        ParamSpec(name="ANGLE_MAX", default=3000.0),
    ),
    limits={
        "cruise_speed_m_s": LimitParam(param="WPNAV_SPEED", to_si=0.01),
        "max_speed_m_s": LimitParam(param="WPNAV_SPEED", to_si=0.02),
        "climb_speed_m_s": LimitParam(param="WPNAV_SPEED_UP", to_si=0.01),
        "descent_speed_m_s": LimitParam(param="WPNAV_SPEED_DN", to_si=0.01),
        "accel_m_s2": LimitParam(param="WPNAV_ACCEL", to_si=0.01),
        "trajectory_accel_m_s2": LimitParam(
            param="WPNAV_ACCEL", to_si=0.01 * TRAJECTORY_ACCEL_FRACTION
        ),
        "turn_accel_m_s2": LimitParam(param="WPNAV_ACCEL", to_si=0.01 * TURN_ACCEL_FRACTION),
        "land_speed_m_s": LimitParam(param="LAND_SPEED", to_si=0.01),
        "takeoff_alt_m": LimitParam(param="PILOT_TKOFF_ALT", to_si=0.01),
        "rtl_alt_m": LimitParam(param="RTL_ALT", to_si=0.01),
        "acceptance_radius_m": LimitParam(param="WPNAV_RADIUS", to_si=0.01),
        "disarm_after_land_s": LimitParam(value=1.0),
        "disarm_preflight_s": LimitParam(param="DISARM_DELAY"),
    },
    texts=StatusTexts(
        armed="Arming motors",
        disarmed_by_command="Disarming motors",
        disarmed_by_landing="Disarming motors",
        disarmed_preflight="Disarming motors",
        landed="Land complete",
        mission_started=None,
        mission_finished="Mission complete",
        arm_no_fix="PreArm: Need 3D Fix",
        arm_no_home="PreArm: Need Home",
        arm_battery="PreArm: Battery below minimum",
        arm_mode="Arm: {mode} mode not armable",
        mode_no_position="Mode change to {mode} failed: requires position",
        no_mission="Mode change to AUTO failed: no mission",
        mission_busy="Mode change to AUTO failed: mission being checked",
        takeoff_needs_guided="Takeoff: not possible in {mode}, needs GUIDED",
        low_battery="Battery 1 is low {voltage_v:.2f}V",
    ),
)

PROFILES: dict[str, AutopilotProfile] = {p.name: p for p in (PX4, ARDUPILOT)}
