"""Flight-mode and arming rules: when arming or a mode switch is refused and why, what entering
a mode does, arming and disarming, and the automatic disarms and the low-battery RTL.
"""

from __future__ import annotations

import logging

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from .identity import Behaviour, FlightMode
from .kinematics import Setpoint
from .mission_items import NAV_COMMANDS
from .state import RtlPhase, VehicleState

logger = logging.getLogger(__name__)


def arm_refusal(v: VehicleState) -> str | None:
    """Why arming is refused now, or None."""
    texts = v.profile.texts
    if not v.gps.fix(v.t_sim_s).has_3d_fix:
        return texts.arm_no_fix
    if v.home is None:
        return texts.arm_no_home
    if v.battery.low:
        return texts.arm_battery
    if not v.mode.armable:
        return texts.arm_mode.format(mode=v.mode.name)
    return None


def arm(v: VehicleState) -> None:
    """Arm now (the caller has checked ``arm_refusal``)."""
    v.armed = True
    v.armed_at_s = v.t_sim_s
    v.flew_since_arming = False
    v.touchdown_at_s = None
    v.status_text(v.profile.texts.armed)


def disarm(v: VehicleState, reason: str) -> None:
    """Disarm now, saying why in a STATUSTEXT."""
    v.armed = False
    v.target = None
    v.status_text(reason)


def request_mode(v: VehicleState, mode: FlightMode) -> int:
    """Switch mode if the vehicle can; returns the MAV_RESULT."""
    refusal = _mode_refusal(v, mode)
    if refusal is not None:
        v.status_text(refusal, mavlink.MAV_SEVERITY_CRITICAL)
        return mavlink.MAV_RESULT_DENIED
    if mode.behaviour is Behaviour.MISSION and v.t_sim_s < v.mission_checked_at_s:
        # PX4 ACKs the mode command, then refuses it while it checks the new mission.
        v.status_text(v.profile.texts.mission_busy, mavlink.MAV_SEVERITY_CRITICAL)
        return mavlink.MAV_RESULT_ACCEPTED
    if mode.name != v.mode.name:
        logger.info("sys %d mode %s -> %s", v.config.system_id, v.mode.name, mode.name)
        enter(v, mode)
    return mavlink.MAV_RESULT_ACCEPTED


def _mode_refusal(v: VehicleState, mode: FlightMode) -> str | None:
    texts = v.profile.texts
    if mode.behaviour is not Behaviour.HOLD and (v.home is None or v.gps.in_glitch(v.t_sim_s)):
        # no valid global position (before home, or while the GPS is glitching): PX4 denies
        # "Switching to Mission is currently not available", ArduPilot "requires position"
        return texts.mode_no_position.format(mode=mode.text_name)
    if mode.behaviour is Behaviour.MISSION:
        nav = [i for i in v.flyable_items() if i.command in NAV_COMMANDS]
        if not nav:
            return texts.no_mission
        if (
            v.profile.auto_needs_takeoff_item
            and v.armed
            and not v.in_air
            and nav[0].command != mavlink.MAV_CMD_NAV_TAKEOFF
        ):
            return "Auto: Missing Takeoff Cmd"
    return None


def enter(v: VehicleState, mode: FlightMode) -> None:
    """Switch to ``mode`` unchecked: hold here, start the RTL climb, or (re)start the mission."""
    v.mode = mode
    here = Setpoint(
        east_m=v.body.east_m,
        north_m=v.body.north_m,
        up_m=v.body.up_m,
        speed_m_s=v.cruise_speed_m_s,
    )
    if mode.behaviour in (Behaviour.HOLD, Behaviour.GUIDED):
        v.target = here if v.in_air else None
    elif mode.behaviour is Behaviour.RTL:
        v.rtl_phase = RtlPhase.CLIMB
    elif mode.behaviour is Behaviour.MISSION:
        if v.mission_complete or v.mission_current >= len(v.mission.items):
            v.reset_mission_progress()
        v.mission_climb_done = v.in_air
        v.hold_until_s = None
        v.leg_start_m = None
        if v.profile.texts.mission_started is not None:
            v.status_text(v.profile.texts.mission_started)


def failsafes(v: VehicleState, setpoint: Setpoint | None) -> None:
    """Low-battery RTL in the air; auto-disarm after landing or when armed but not taking off."""
    if not v.armed:
        return
    if v.battery.low and not v.battery_failsafe_done and v.in_air:
        v.battery_failsafe_done = True
        text = v.profile.texts.low_battery.format(voltage_v=v.battery.voltage_v)
        v.status_text(text, mavlink.MAV_SEVERITY_CRITICAL)
        if v.mode.behaviour not in (Behaviour.RTL, Behaviour.LAND):
            enter(v, v.profile.mode_named(v.profile.rtl_mode))
    if v.in_air:
        return
    climbing = setpoint is not None and not setpoint.descend_only and setpoint.up_m > 0.5
    texts = v.profile.texts
    if v.flew_since_arming and v.touchdown_at_s is not None:
        if v.t_sim_s - v.touchdown_at_s >= v.limits.disarm_after_land_s:
            disarm(v, texts.disarmed_by_landing)
    elif (
        not v.flew_since_arming
        and not climbing
        and v.t_sim_s - v.armed_at_s >= v.limits.disarm_preflight_s
    ):
        disarm(v, texts.disarmed_preflight)
