"""Telemetry messages built from the vehicle's state: each function builds the MAVLink message
it is named after (units as the MAVLink spec gives them: degE7, mm, cm/s, cdeg, mV, cA).
"""

from __future__ import annotations

from collections.abc import Callable

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from . import estimator_messages
from .identity import Behaviour
from .mode_rules import arm_refusal
from .state import VehicleState

Builder = Callable[[VehicleState, mavlink.MAVLink], "mavlink.MAVLink_message | None"]


def heartbeat(v: VehicleState, mav: mavlink.MAVLink) -> mavlink.MAVLink_message:
    base_mode = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    if v.armed:
        base_mode |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    if v.mode.behaviour is not Behaviour.HOLD:
        base_mode |= mavlink.MAV_MODE_FLAG_GUIDED_ENABLED | mavlink.MAV_MODE_FLAG_AUTO_ENABLED
    base_mode |= mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
    if v.battery.low and v.armed:
        status = mavlink.MAV_STATE_CRITICAL
    elif v.armed:
        status = mavlink.MAV_STATE_ACTIVE
    else:
        status = mavlink.MAV_STATE_STANDBY
    return mav.heartbeat_encode(
        mavlink.MAV_TYPE_QUADROTOR,
        v.profile.mav_autopilot,
        base_mode,
        v.mode.custom_mode,
        status,
        3,
    )


def sys_status(v: VehicleState, mav: mavlink.MAVLink) -> mavlink.MAVLink_message:
    sensors = (
        mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO
        | mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL
        | mavlink.MAV_SYS_STATUS_SENSOR_3D_MAG
        | mavlink.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
        | mavlink.MAV_SYS_STATUS_SENSOR_GPS
        | mavlink.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
        | mavlink.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
        | mavlink.MAV_SYS_STATUS_SENSOR_YAW_POSITION
        | mavlink.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
        | mavlink.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
        | mavlink.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
        | mavlink.MAV_SYS_STATUS_AHRS
        | mavlink.MAV_SYS_STATUS_SENSOR_BATTERY
        | mavlink.MAV_SYS_STATUS_PREARM_CHECK
    )
    health = sensors
    fix = v.gps.fix(v.t_sim_s)
    if not fix.has_3d_fix or v.gps.in_glitch(v.t_sim_s):
        health &= ~mavlink.MAV_SYS_STATUS_SENSOR_GPS
    if v.battery.low:
        health &= ~mavlink.MAV_SYS_STATUS_SENSOR_BATTERY
    if not v.armed and arm_refusal(v) is not None:
        health &= ~mavlink.MAV_SYS_STATUS_PREARM_CHECK
    return mav.sys_status_encode(
        sensors,
        sensors,
        health,
        250,
        round(v.battery.voltage_v * 1000),
        round(v.battery.current_a * 100),
        round(v.battery.remaining_pct),
        0,
        0,
        0,
        0,
        0,
        0,
    )


def system_time(v: VehicleState, mav: mavlink.MAVLink) -> mavlink.MAVLink_message:
    return mav.system_time_encode(v.time_unix_usec(v.t_sim_s), int(v.t_sim_s * 1000) & 0xFFFFFFFF)


def gps_raw_int(v: VehicleState, mav: mavlink.MAVLink) -> mavlink.MAVLink_message:
    fix = v.gps.fix(v.t_sim_s)
    if fix.has_3d_fix:
        lat, lon, alt = v.reported_position()
    else:
        lat, lon, alt = 0.0, 0.0, 0.0
    cog_cdeg = round(v.body.yaw_deg * 100) % 36000
    return mav.gps_raw_int_encode(
        v.time_unix_usec(v.t_sim_s),
        fix.fix_type,
        round(lat * 1e7),
        round(lon * 1e7),
        round(alt * 1000),
        round(fix.eph_m * 100),
        round(fix.epv_m * 100),
        round(v.body.ground_speed_m_s * 100),
        cog_cdeg,
        fix.satellites,
        round(alt * 1000),
        round(fix.eph_m * 1000),
        round(fix.epv_m * 1000),
        300,
        50000,
        0,
    )


def global_position_int(v: VehicleState, mav: mavlink.MAVLink) -> mavlink.MAVLink_message | None:
    fix = v.gps.fix(v.t_sim_s)
    if fix.has_3d_fix:
        lat, lon, alt = v.reported_position()
    elif v.profile.global_position_before_fix:
        lat, lon, alt = 0.0, 0.0, 0.0  # ArduPilot reports zeros until the GPS is ready
    else:
        return None  # PX4 publishes no global position before it has one
    b = v.body
    return mav.global_position_int_encode(
        int(v.t_sim_s * 1000) & 0xFFFFFFFF,
        round(lat * 1e7),
        round(lon * 1e7),
        round(alt * 1000),
        round(b.up_m * 1000),
        round(b.v_north_m_s * 100),
        round(b.v_east_m_s * 100),
        round(-b.v_up_m_s * 100),
        round(b.yaw_deg * 100) % 36000,
    )


def attitude(v: VehicleState, mav: mavlink.MAVLink) -> mavlink.MAVLink_message:
    roll, pitch, yaw = estimator_messages.attitude_rad(v)
    return mav.attitude_encode(int(v.t_sim_s * 1000) & 0xFFFFFFFF, roll, pitch, yaw, 0.0, 0.0, 0.0)


def vfr_hud(v: VehicleState, mav: mavlink.MAVLink) -> mavlink.MAVLink_message:
    b = v.body
    throttle = 0 if not v.in_air else 50
    return mav.vfr_hud_encode(
        b.ground_speed_m_s,
        b.ground_speed_m_s,
        round(b.yaw_deg) % 360,
        throttle,
        v.datum_amsl_m + b.up_m,
        b.v_up_m_s,
    )


def battery_status(v: VehicleState, mav: mavlink.MAVLink) -> mavlink.MAVLink_message:
    cfg = v.battery.config
    cell_mv = round(v.battery.voltage_v / cfg.cells * 1000)
    voltages = [cell_mv] * cfg.cells + [0xFFFF] * (10 - cfg.cells)
    charge_state = (
        mavlink.MAV_BATTERY_CHARGE_STATE_LOW
        if v.battery.low
        else mavlink.MAV_BATTERY_CHARGE_STATE_OK
    )
    return mav.battery_status_encode(
        0,
        mavlink.MAV_BATTERY_FUNCTION_ALL,
        mavlink.MAV_BATTERY_TYPE_LIPO,
        0x7FFF,
        voltages,
        round(v.battery.current_a * 100),
        round(v.battery.consumed_mah),
        -1,
        round(v.battery.remaining_pct),
        0,
        charge_state,
        [0, 0, 0, 0],
        0,
        0,
    )


def extended_sys_state(v: VehicleState, mav: mavlink.MAVLink) -> mavlink.MAVLink_message:
    return mav.extended_sys_state_encode(mavlink.MAV_VTOL_STATE_UNDEFINED, v.landed_state())


def home_position(v: VehicleState, mav: mavlink.MAVLink) -> mavlink.MAVLink_message | None:
    if v.home is None:
        return None
    h = v.home
    return mav.home_position_encode(
        round(h.lat_deg * 1e7),
        round(h.lon_deg * 1e7),
        round(h.alt_amsl_m * 1000),
        0.0,
        0.0,
        0.0,
        [1.0, 0.0, 0.0, 0.0],
        0.0,
        0.0,
        0.0,
        v.time_unix_usec(v.t_sim_s),
    )


def mission_current_msg(v: VehicleState, mav: mavlink.MAVLink) -> mavlink.MAVLink_message:
    total = len(v.mission.items)
    if total == 0:
        state = mavlink.MISSION_STATE_NO_MISSION
    elif v.mission_complete:
        state = mavlink.MISSION_STATE_COMPLETE
    elif v.mode.behaviour is Behaviour.MISSION and v.armed:
        state = mavlink.MISSION_STATE_ACTIVE
    elif v.mission_reached >= 0:
        state = mavlink.MISSION_STATE_PAUSED
    else:
        state = mavlink.MISSION_STATE_NOT_STARTED
    seq = min(v.mission_current, max(total - 1, 0))
    in_mission = int(v.mode.behaviour is Behaviour.MISSION)
    return mav.mission_current_encode(seq, total, state, in_mission)


def mission_item_reached(v: VehicleState, mav: mavlink.MAVLink) -> mavlink.MAVLink_message | None:
    if v.mission_reached < 0:
        return None
    return mav.mission_item_reached_encode(v.mission_reached)


def autopilot_version(v: VehicleState, mav: mavlink.MAVLink) -> mavlink.MAVLink_message:
    uid = 0x5354_5542_0000_0000 | v.config.system_id  # "STUB" + system id
    return mav.autopilot_version_encode(
        v.profile.capabilities,
        v.profile.flight_sw_version,
        0,
        0,
        0,
        [0] * 8,
        [0] * 8,
        [0] * 8,
        0x5354,
        0x0001,
        uid,
        [0] * 18,
    )


BUILDERS: dict[int, Builder] = {
    mavlink.MAVLINK_MSG_ID_HEARTBEAT: heartbeat,
    mavlink.MAVLINK_MSG_ID_SYS_STATUS: sys_status,
    mavlink.MAVLINK_MSG_ID_SYSTEM_TIME: system_time,
    mavlink.MAVLINK_MSG_ID_GPS_RAW_INT: gps_raw_int,
    mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: global_position_int,
    mavlink.MAVLINK_MSG_ID_ATTITUDE: attitude,
    mavlink.MAVLINK_MSG_ID_VFR_HUD: vfr_hud,
    mavlink.MAVLINK_MSG_ID_BATTERY_STATUS: battery_status,
    mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: extended_sys_state,
    mavlink.MAVLINK_MSG_ID_HOME_POSITION: home_position,
    mavlink.MAVLINK_MSG_ID_MISSION_ITEM_REACHED: mission_item_reached,
    mavlink.MAVLINK_MSG_ID_MISSION_CURRENT: mission_current_msg,
    mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION: autopilot_version,
    **estimator_messages.BUILDERS,
}
