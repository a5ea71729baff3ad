"""Guidance outside the mission: land, return to launch and guided go-to targets.

Setpoints are in the vehicle's frame: flat-earth East-North-Up metres about the configured home.
"""

from __future__ import annotations

import math

from .kinematics import Setpoint
from .state import RtlPhase, VehicleState

ALT_ACCEPT_M = 1.0  # vertical acceptance for waypoints and takeoff
LAND_SLOW_BELOW_M = 10.0  # below this height the land speed applies


def land_setpoint(v: VehicleState, over: tuple[float, float] | None) -> Setpoint | None:
    """Fly over ``over`` (east, north m) if given, then descend; None once on the ground."""
    if over is not None:
        east, north = over
        if v.body.horizontal_distance_m(east, north) > v.limits.acceptance_radius_m:
            return Setpoint(
                east_m=east, north_m=north, up_m=v.body.up_m, speed_m_s=v.cruise_speed_m_s
            )
    if not v.in_air:
        return None
    return _descend_setpoint(v)


def _descend_setpoint(v: VehicleState) -> Setpoint:
    speed = (
        v.limits.land_speed_m_s if v.body.up_m < LAND_SLOW_BELOW_M else v.limits.descent_speed_m_s
    )
    return Setpoint(
        east_m=v.body.east_m,
        north_m=v.body.north_m,
        up_m=0.0,
        speed_m_s=0.0,
        vertical_speed_m_s=speed,
        descend_only=True,
    )


def rtl_setpoint(v: VehicleState) -> Setpoint | None:
    """Climb to the return altitude, fly home, land; None once landed."""
    rtl_up = max(v.limits.rtl_alt_m, 0.0)
    home_e, home_n, _ = (
        (0.0, 0.0, 0.0)
        if v.home is None
        else v.frame.to_enu(v.home.lat_deg, v.home.lon_deg, v.home.alt_amsl_m)
    )
    if v.rtl_phase is RtlPhase.CLIMB:
        if not v.in_air:
            return None
        if v.body.up_m >= rtl_up - ALT_ACCEPT_M or (
            v.body.horizontal_distance_m(home_e, home_n) < v.limits.acceptance_radius_m
        ):
            v.rtl_phase = RtlPhase.RETURN
            v.rtl_return_up_m = v.body.up_m  # PX4 returns at or above RTL_RETURN_ALT
        else:
            return Setpoint(
                east_m=v.body.east_m,
                north_m=v.body.north_m,
                up_m=rtl_up,
                speed_m_s=v.cruise_speed_m_s,
            )
    if v.rtl_phase is RtlPhase.RETURN:
        if v.body.horizontal_distance_m(home_e, home_n) > 0.5:
            return Setpoint(
                east_m=home_e,
                north_m=home_n,
                up_m=v.rtl_return_up_m,
                speed_m_s=v.cruise_speed_m_s,
            )
        v.rtl_phase = RtlPhase.LAND
    if not v.in_air:
        return None
    return _descend_setpoint(v)


def go_to(
    v: VehicleState,
    lat_deg: float,
    lon_deg: float,
    alt_rel_m: float,
    alt_amsl_m: float | None,
    speed_m_s: float | None,
) -> None:
    """Fly to a point (WGS84 deg; altitude AMSL on the vehicle's datum if given, else relative
    to the configured home, m) at ``speed_m_s`` (None: cruise) and hover; NaN (or zero)
    coordinates keep the current value."""
    here = v.frame.to_geo(v.body.east_m, v.body.north_m, 0.0)
    lat = lat_deg if math.isfinite(lat_deg) and lat_deg != 0.0 else here.lat_deg
    lon = lon_deg if math.isfinite(lon_deg) and lon_deg != 0.0 else here.lon_deg
    if alt_amsl_m is not None and math.isfinite(alt_amsl_m):
        up = alt_amsl_m - v.datum_amsl_m
    elif math.isfinite(alt_rel_m):
        up = alt_rel_m
    else:
        up = v.body.up_m
    east, north, _ = v.frame.to_enu(lat, lon, 0.0)
    v.target = Setpoint(
        east_m=east, north_m=north, up_m=up, speed_m_s=speed_m_s or v.cruise_speed_m_s
    )
