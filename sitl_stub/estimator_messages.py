"""The estimator's high-rate messages PX4 streams on its onboard link, built from the vehicle's
state: ATTITUDE_QUATERNION, HIGHRES_IMU, LOCAL_POSITION_NED, ODOMETRY, ALTITUDE and TIMESYNC
requests (units as the MAVLink spec gives them: m, m/s, rad, rad/s, m/s^2, gauss, hPa, degC).

The local frame is North-East-Down metres about home; positions carry the GPS error that
GLOBAL_POSITION_INT carries, so every position message agrees. The point mass has no rotational
dynamics: body rates are zero, attitude is the tilt that makes its horizontal acceleration.
"""

from __future__ import annotations

import math
from collections.abc import Callable

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from .state import VehicleState
from .telemetry import wrap_pi

GRAVITY_M_S2 = 9.80665
EARTH_FIELD_NED_GAUSS = (0.21, -0.03, 0.44)  # about Raleigh, NC: 0.49 G, inclination 64 deg
HIGHRES_IMU_ALL_FIELDS = 0x1FFF  # acc, gyro, mag (x, y, z), abs and diff pressure, alt, temp
UNKNOWN_COVARIANCE = [math.nan] + [0.0] * 20  # MAVLink: NaN first = covariance unknown


def attitude_rad(v: VehicleState) -> tuple[float, float, float]:
    """Roll, pitch, yaw (rad, yaw from north, wrapped to [-pi, pi)) of the tilt that produces
    the horizontal acceleration: forward acceleration pitches the nose down."""
    b = v.body
    yaw = math.radians(b.yaw_deg)
    a_fwd = b.accel_north_m_s2 * math.cos(yaw) + b.accel_east_m_s2 * math.sin(yaw)
    a_right = -b.accel_north_m_s2 * math.sin(yaw) + b.accel_east_m_s2 * math.cos(yaw)
    pitch = -math.atan2(a_fwd, GRAVITY_M_S2)
    roll = math.atan2(a_right, GRAVITY_M_S2)
    return roll, pitch, wrap_pi(yaw)


def quaternion(roll: float, pitch: float, yaw: float) -> list[float]:
    """Hamilton quaternion (w, x, y, z) of the ZYX Euler angles (rad), body FRD to NED."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return [cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy]


def ned_to_body(vec_ned: tuple[float, float, float], roll: float, pitch: float,
                yaw: float) -> tuple[float, float, float]:
    """A NED vector in body FRD axes (the transpose of the ZYX rotation)."""
    n, e, d = vec_ned
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    x = cp * cy * n + cp * sy * e - sp * d
    y = (sr * sp * cy - cr * sy) * n + (sr * sp * sy + cr * cy) * e + sr * cp * d
    z = (cr * sp * cy + sr * sy) * n + (cr * sp * sy - sr * cy) * e + cr * cp * d
    return x, y, z


def local_ned_m(v: VehicleState) -> tuple[float, float, float]:
    """Position North-East-Down about home, metres, with the GPS error."""
    fix = v.gps.fix(v.t_sim_s)
    b = v.body
    return b.north_m + fix.error_north_m, b.east_m + fix.error_east_m, -b.up_m


def velocity_ned_m_s(v: VehicleState) -> tuple[float, float, float]:
    """Velocity North-East-Down, m/s."""
    b = v.body
    return b.v_north_m_s, b.v_east_m_s, -b.v_up_m_s


def attitude_quaternion(v: VehicleState, mav: mavlink.MAVLink) -> mavlink.MAVLink_message:
    q = quaternion(*attitude_rad(v))
    return mav.attitude_quaternion_encode(
        int(v.t_sim_s * 1000) & 0xFFFFFFFF, *q, 0.0, 0.0, 0.0, [0.0, 0.0, 0.0, 0.0]
    )


def highres_imu(v: VehicleState, mav: mavlink.MAVLink) -> mavlink.MAVLink_message:
    roll, pitch, yaw = attitude_rad(v)
    b = v.body
    # specific force = acceleration - gravity (NED, gravity +down), read in body axes
    acc = ned_to_body((b.accel_north_m_s2, b.accel_east_m_s2, -GRAVITY_M_S2), roll, pitch, yaw)
    mag = ned_to_body(EARTH_FIELD_NED_GAUSS, roll, pitch, yaw)
    alt_amsl_m = v.datum_amsl_m + b.up_m
    pressure_hpa = 1013.25 * (1.0 - 2.25577e-5 * alt_amsl_m) ** 5.25588  # ISA
    return mav.highres_imu_encode(
        v.time_unix_usec(v.t_sim_s), *acc, 0.0, 0.0, 0.0, *mag, pressure_hpa, 0.0, alt_amsl_m,
        15.0 - 0.0065 * alt_amsl_m, HIGHRES_IMU_ALL_FIELDS, 0,
    )


def local_position_ned(v: VehicleState, mav: mavlink.MAVLink) -> mavlink.MAVLink_message:
    return mav.local_position_ned_encode(
        int(v.t_sim_s * 1000) & 0xFFFFFFFF, *local_ned_m(v), *velocity_ned_m_s(v)
    )


def odometry(v: VehicleState, mav: mavlink.MAVLink) -> mavlink.MAVLink_message:
    angles = attitude_rad(v)
    return mav.odometry_encode(
        v.time_unix_usec(v.t_sim_s), mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_FRAME_BODY_FRD,
        *local_ned_m(v), quaternion(*angles), *ned_to_body(velocity_ned_m_s(v), *angles),
        0.0, 0.0, 0.0, UNKNOWN_COVARIANCE, UNKNOWN_COVARIANCE, 0,
        mavlink.MAV_ESTIMATOR_TYPE_GPS_INS, 100,
    )


def altitude(v: VehicleState, mav: mavlink.MAVLink) -> mavlink.MAVLink_message:
    up_m = v.body.up_m
    amsl_m = v.datum_amsl_m + up_m
    # flat ground at home: the height above terrain is the height above home
    return mav.altitude_encode(v.time_unix_usec(v.t_sim_s), amsl_m, amsl_m, up_m, up_m, up_m,
                               up_m)


def timesync_request(v: VehicleState, mav: mavlink.MAVLink) -> mavlink.MAVLink_message:
    return mav.timesync_encode(0, int(v.t_sim_s * 1e9))


BUILDERS: dict[int, Callable[[VehicleState, mavlink.MAVLink], mavlink.MAVLink_message]] = {
    mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: attitude_quaternion,
    mavlink.MAVLINK_MSG_ID_HIGHRES_IMU: highres_imu,
    mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: local_position_ned,
    mavlink.MAVLINK_MSG_ID_ODOMETRY: odometry,
    mavlink.MAVLINK_MSG_ID_ALTITUDE: altitude,
    mavlink.MAVLINK_MSG_ID_TIMESYNC: timesync_request,
}
