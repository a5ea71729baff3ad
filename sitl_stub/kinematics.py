"""Point-mass multicopter kinematics in a local East-North-Up frame centred on home.

Straight segments toward a setpoint at a commanded horizontal speed, with horizontal
acceleration and vertical speed limits; the ground is flat at home altitude (``up_m = 0``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

EARTH_RADIUS_M = 6378137.0
VERTICAL_ACCEL_M_S2 = 2.0
ON_GROUND_UP_M = 0.05


@dataclass(frozen=True, kw_only=True)
class FlightLimits:
    """Limits the autopilot's parameters impose, in SI units."""

    cruise_speed_m_s: float
    max_speed_m_s: float
    climb_speed_m_s: float
    descent_speed_m_s: float
    accel_m_s2: float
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
    waypoints, so the vehicle brakes only as much as the next turn needs); ``descend_only``
    ignores the horizontal target and sinks at ``vertical_speed_m_s`` until the ground.
    """

    east_m: float
    north_m: float
    up_m: float
    speed_m_s: float
    exit_speed_m_s: float = 0.0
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


def _approach_speed(dist_m: float, cruise_m_s: float, exit_m_s: float, accel_m_s2: float) -> float:
    # Brake so that the speed at the target is exit_m_s: v^2 = v_exit^2 + 2 a d.
    return min(cruise_m_s, math.sqrt(exit_m_s * exit_m_s + 2.0 * accel_m_s2 * dist_m))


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
        ve_des, vn_des, vu_des = 0.0, 0.0, 0.0
        if setpoint is not None and not setpoint.descend_only:
            de = setpoint.east_m - self.east_m
            dn = setpoint.north_m - self.north_m
            dist_m = math.hypot(de, dn)
            if dist_m > 1e-3:
                cruise = min(setpoint.speed_m_s, limits.max_speed_m_s)
                speed = _approach_speed(dist_m, cruise, setpoint.exit_speed_m_s, limits.accel_m_s2)
                ve_des, vn_des = de / dist_m * speed, dn / dist_m * speed
            du = setpoint.up_m - self.up_m
            vu_des = math.copysign(math.sqrt(2.0 * VERTICAL_ACCEL_M_S2 * abs(du)), du)
            vu_des = max(-limits.descent_speed_m_s, min(limits.climb_speed_m_s, vu_des))
        elif setpoint is not None:
            vu_des = -(setpoint.vertical_speed_m_s or limits.land_speed_m_s)

        # Horizontal: velocity change limited by the acceleration limit.
        dve, dvn = ve_des - self.v_east_m_s, vn_des - self.v_north_m_s
        dv = math.hypot(dve, dvn)
        dv_max = limits.accel_m_s2 * dt_s
        if dv > dv_max:
            dve, dvn = dve / dv * dv_max, dvn / dv * dv_max
        self.accel_east_m_s2, self.accel_north_m_s2 = dve / dt_s, dvn / dt_s
        self.v_east_m_s += dve
        self.v_north_m_s += dvn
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
