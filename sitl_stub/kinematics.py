"""Point-mass multicopter kinematics in a local East-North-Up frame centred on home.

The vehicle follows the line from a leg's start to its target (or flies straight at the target)
at a commanded horizontal speed. Along the line it speeds up and plans its braking at the
autopilot's trajectory acceleration; across it it is pulled back onto the line at the turn
acceleration, which also bounds the whole horizontal acceleration while it speeds up (a turn
shares it); braking may use the acceleration limit. Vertical speed is limited; the ground is
flat at home altitude (``up_m = 0``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

EARTH_RADIUS_M = 6378137.0
VERTICAL_ACCEL_M_S2 = 2.0
ON_GROUND_UP_M = 0.05
POSITION_GAIN_1_S = 1.0
"""Speed per metre of position error close to a stop (m/s per m): PX4's MPC_XY_P and MPC_Z_P
are about 1. Further out the braking curve binds."""


@dataclass(frozen=True, kw_only=True)
class FlightLimits:
    """Limits the autopilot's parameters impose, in SI units.

    ``accel_m_s2`` bounds the horizontal acceleration; ``trajectory_accel_m_s2`` is what the
    autopilot's trajectory plans a speed change along the path with (speeding up, the braking
    curve into a waypoint, the corner speed); ``turn_accel_m_s2`` is what it turns and keeps to
    the line with. Both are below the limit, as a jerk-limited trajectory averages.
    """

    cruise_speed_m_s: float
    max_speed_m_s: float
    climb_speed_m_s: float
    descent_speed_m_s: float
    accel_m_s2: float
    trajectory_accel_m_s2: float
    turn_accel_m_s2: float
    land_speed_m_s: float
    takeoff_alt_m: float
    rtl_alt_m: float
    acceptance_radius_m: float
    disarm_after_land_s: float
    disarm_preflight_s: float


@dataclass(frozen=True, kw_only=True)
class Setpoint:
    """Where to go, in metres ENU relative to home, and how fast (m/s).

    ``exit_speed_m_s`` is the horizontal speed wanted on arrival (above 0 for fly-through
    waypoints, so the vehicle brakes only as much as the next turn needs); ``leg_start_m``
    (east, north m) is where the leg began: the vehicle keeps to the line from there to the
    target (None: straight at the target from wherever it is); ``descend_only`` ignores the
    horizontal target and sinks at ``vertical_speed_m_s`` until the ground.
    """

    east_m: float
    north_m: float
    up_m: float
    speed_m_s: float
    exit_speed_m_s: float = 0.0
    leg_start_m: tuple[float, float] | None = None
    vertical_speed_m_s: float | None = None
    descend_only: bool = False


@dataclass(frozen=True, kw_only=True)
class GeoPoint:
    """WGS84 latitude and longitude in degrees, altitude AMSL in metres."""

    lat_deg: float
    lon_deg: float
    alt_amsl_m: float


class LocalFrame:
    """Flat-earth conversion between WGS84 and ENU metres about an origin (good to a few km)."""

    def __init__(self, origin: GeoPoint) -> None:
        self.origin = origin
        self._cos_lat = math.cos(math.radians(origin.lat_deg))

    def to_enu(
        self, lat_deg: float, lon_deg: float, alt_amsl_m: float
    ) -> tuple[float, float, float]:
        """(east_m, north_m, up_m) of a WGS84 point."""
        north_m = math.radians(lat_deg - self.origin.lat_deg) * EARTH_RADIUS_M
        east_m = math.radians(lon_deg - self.origin.lon_deg) * EARTH_RADIUS_M * self._cos_lat
        return east_m, north_m, alt_amsl_m - self.origin.alt_amsl_m

    def to_geo(self, east_m: float, north_m: float, up_m: float) -> GeoPoint:
        """WGS84 point of ENU metres about the origin."""
        lat_deg = self.origin.lat_deg + math.degrees(north_m / EARTH_RADIUS_M)
        lon_deg = self.origin.lon_deg + math.degrees(east_m / (EARTH_RADIUS_M * self._cos_lat))
        return GeoPoint(lat_deg=lat_deg, lon_deg=lon_deg, alt_amsl_m=self.origin.alt_amsl_m + up_m)


def approach_speed_m_s(
    dist_m: float, cruise_m_s: float, exit_m_s: float, accel_m_s2: float
) -> float:
    """Speed (m/s) wanted ``dist_m`` metres before a point to pass it at ``exit_m_s``: on the
    braking curve v^2 = v_exit^2 + 2 a d, proportional to the distance close to a stop, at most
    ``cruise_m_s``."""
    braking = math.sqrt(exit_m_s * exit_m_s + 2.0 * accel_m_s2 * dist_m)
    return min(cruise_m_s, exit_m_s + POSITION_GAIN_1_S * dist_m, braking)


def _clip(value: float, limit: float) -> float:
    return max(-limit, min(limit, value))


class PointMass:
    """Position (m, ENU about home) and velocity (m/s, ENU) of the vehicle; yaw in degrees
    clockwise from north, following the direction of horizontal motion."""

    def __init__(self) -> None:
        self.east_m = 0.0
        self.north_m = 0.0
        self.up_m = 0.0
        self.v_east_m_s = 0.0
        self.v_north_m_s = 0.0
        self.v_up_m_s = 0.0
        self.yaw_deg = 0.0
        self.accel_east_m_s2 = 0.0
        self.accel_north_m_s2 = 0.0

    @property
    def on_ground(self) -> bool:
        """True when resting on the ground (flat at home altitude)."""
        return self.up_m <= ON_GROUND_UP_M and self.v_up_m_s <= 0.0

    @property
    def ground_speed_m_s(self) -> float:
        """Horizontal speed in m/s."""
        return math.hypot(self.v_east_m_s, self.v_north_m_s)

    def horizontal_distance_m(self, east_m: float, north_m: float) -> float:
        """Horizontal distance in metres from the vehicle to a point ENU about home."""
        return math.hypot(east_m - self.east_m, north_m - self.north_m)

    def step(self, dt_s: float, setpoint: Setpoint | None, limits: FlightLimits) -> None:
        """Advance ``dt_s`` simulated seconds toward ``setpoint`` (None: stop where you are)."""
        accel_e, accel_n = -self.v_east_m_s / dt_s, -self.v_north_m_s / dt_s
        vu_des = 0.0
        if setpoint is not None and not setpoint.descend_only:
            accel_e, accel_n = self._path_accel_m_s2(dt_s, setpoint, limits)
            du = setpoint.up_m - self.up_m
            vu_des = math.copysign(
                approach_speed_m_s(abs(du), math.inf, 0.0, VERTICAL_ACCEL_M_S2), du
            )
            vu_des = max(-limits.descent_speed_m_s, min(limits.climb_speed_m_s, vu_des))
        elif setpoint is not None:
            vu_des = -(setpoint.vertical_speed_m_s or limits.land_speed_m_s)

        # The horizontal acceleration is bounded as a vector.
        accel = math.hypot(accel_e, accel_n)
        if accel > limits.accel_m_s2:
            accel_e *= limits.accel_m_s2 / accel
            accel_n *= limits.accel_m_s2 / accel
        self.accel_east_m_s2, self.accel_north_m_s2 = accel_e, accel_n
        self.v_east_m_s += accel_e * dt_s
        self.v_north_m_s += accel_n * dt_s
        dvu = vu_des - self.v_up_m_s
        dvu_max = VERTICAL_ACCEL_M_S2 * dt_s
        self.v_up_m_s += max(-dvu_max, min(dvu_max, dvu))

        self.east_m += self.v_east_m_s * dt_s
        self.north_m += self.v_north_m_s * dt_s
        self.up_m += self.v_up_m_s * dt_s
        if self.up_m <= 0.0:
            # Touching the flat ground stops all motion (no sliding).
            self.up_m = 0.0
            self.v_up_m_s = self.v_east_m_s = self.v_north_m_s = 0.0
        if self.ground_speed_m_s > 0.5:
            self.yaw_deg = math.degrees(math.atan2(self.v_east_m_s, self.v_north_m_s)) % 360.0

    def _path_accel_m_s2(
        self, dt_s: float, setpoint: Setpoint, limits: FlightLimits
    ) -> tuple[float, float]:
        """Horizontal acceleration (east, north m/s^2, before the vector bound) toward
        ``setpoint``, worked out along and across the line flown."""
        to_east, to_north = setpoint.east_m - self.east_m, setpoint.north_m - self.north_m
        line_e, line_n = to_east, to_north
        if setpoint.leg_start_m is not None:
            line_e = setpoint.east_m - setpoint.leg_start_m[0]
            line_n = setpoint.north_m - setpoint.leg_start_m[1]
        if math.hypot(line_e, line_n) < 1e-3:
            line_e, line_n = to_east, to_north
        length = math.hypot(line_e, line_n)
        if length < 1e-3:
            return -self.v_east_m_s / dt_s, -self.v_north_m_s / dt_s
        ue, un = line_e / length, line_n / length  # along the line; (-un, ue) is its left
        to_go_m = to_east * ue + to_north * un
        left_of_line_m = to_east * un - to_north * ue
        v_along = self.v_east_m_s * ue + self.v_north_m_s * un
        v_left = -self.v_east_m_s * un + self.v_north_m_s * ue

        cruise = min(setpoint.speed_m_s, limits.max_speed_m_s)
        plan_accel = limits.trajectory_accel_m_s2
        if to_go_m >= 0.0:
            along_des = approach_speed_m_s(to_go_m, cruise, setpoint.exit_speed_m_s, plan_accel)
        else:  # past the target without reaching it: come back
            along_des = -approach_speed_m_s(-to_go_m, cruise, 0.0, plan_accel)
        left_des = -math.copysign(
            approach_speed_m_s(abs(left_of_line_m), cruise, 0.0, limits.turn_accel_m_s2),
            left_of_line_m,
        )
        speeding_up = abs(along_des) > abs(v_along) and along_des * v_along >= 0.0
        a_along = _clip(
            (along_des - v_along) / dt_s, plan_accel if speeding_up else limits.accel_m_s2
        )
        a_left = _clip((left_des - v_left) / dt_s, limits.turn_accel_m_s2)
        accel = math.hypot(a_along, a_left)
        if speeding_up and accel > limits.turn_accel_m_s2:  # a turn shares the acceleration
            a_along *= limits.turn_accel_m_s2 / accel
            a_left *= limits.turn_accel_m_s2 / accel
        return a_along * ue - a_left * un, a_along * un + a_left * ue
