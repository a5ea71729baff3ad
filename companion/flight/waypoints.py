"""Where the survey is flown: the mission's ENU origin, the survey as WGS84 waypoints checked
against the flight limits before any upload, and position reports back in ENU.

No mavsdk here, so ``companion plan`` and ``companion analyze`` plan without a vehicle library.
"""

from __future__ import annotations

import numpy as np

from companion.config import Mission
from companion.errors import ConfigError
from companion.flight.types import Home, Position, Waypoint
from companion.geo import GeoOrigin, enu_to_wgs84, wgs84_to_enu
from companion.mission import parallel_track_enu_m


def resolve_origin(mission: Mission, home: Home) -> GeoOrigin:
    """The ENU origin: the mission's point, or home, moved by the configured offset."""
    o = mission.origin
    if o.home or o.lat_deg is None or o.lon_deg is None:
        base = GeoOrigin(lat_deg=home.lat_deg, lon_deg=home.lon_deg, alt_m=home.alt_amsl_m)
    else:
        base = GeoOrigin(lat_deg=o.lat_deg, lon_deg=o.lon_deg, alt_m=o.alt_m)
    if o.offset_east_m == 0 and o.offset_north_m == 0:
        return base
    lat, lon, _ = enu_to_wgs84([o.offset_east_m, o.offset_north_m, 0.0], base)
    return GeoOrigin(lat_deg=float(lat), lon_deg=float(lon), alt_m=base.alt_m)


def plan_waypoints(mission: Mission, origin: GeoOrigin,
                   home: Home) -> tuple[np.ndarray, list[Waypoint]]:
    """The survey in ENU (N, 3) and WGS84, checked against the geofence before any upload."""
    enu = parallel_track_enu_m(mission.survey.area(), mission.flight.altitude_m)
    home_enu = wgs84_to_enu(home.lat_deg, home.lon_deg, origin.alt_m, origin)
    farthest = float(np.max(np.hypot(*(enu[:, :2] - home_enu[:2]).T)))
    flight = mission.flight
    if flight.altitude_m > flight.max_altitude_m:
        raise ConfigError("flight.altitude_m", f"{flight.altitude_m:g} m is above the "
                          f"{flight.max_altitude_m:g} m limit (flight.max_altitude_m)")
    if len(enu) > flight.max_waypoints:
        raise ConfigError("survey", f"{len(enu)} waypoints exceed flight.max_waypoints = "
                          f"{flight.max_waypoints}; widen the spacing or raise the limit")
    limit = flight.max_distance_from_home_m
    if farthest > limit:
        raise ConfigError("flight.max_distance_from_home_m",
                          f"the survey reaches {farthest:.0f} m from home, beyond the "
                          f"{limit:g} m geofence; move the survey or raise the limit")
    return enu, to_waypoints(enu, origin, mission.flight.altitude_m)


def to_waypoints(enu_m: np.ndarray, origin: GeoOrigin, alt_rel_m: float) -> list[Waypoint]:
    """ENU points (M, 3) as WGS84 waypoints at ``alt_rel_m`` above home."""
    geo = enu_to_wgs84(np.column_stack([enu_m[:, :2], np.zeros(len(enu_m))]), origin)
    return [Waypoint(lat_deg=float(g[0]), lon_deg=float(g[1]), alt_rel_m=alt_rel_m)
            for g in geo]


def position_enu_m(p: Position, origin: GeoOrigin, home: Home) -> tuple[float, float, float]:
    """A position report in the mission's ENU frame, metres (up from the height above home)."""
    e, n, _ = wgs84_to_enu(p.lat_deg, p.lon_deg, origin.alt_m, origin)
    return float(e), float(n), p.alt_rel_m + home.alt_amsl_m - origin.alt_m


def flown_position_m(enu_m: tuple[float, float, float],
                     p: Position) -> tuple[float, float, float]:
    """A position in the frame the waypoints are planned and flown in: east and north of its
    ENU position (metres about the origin), up as the autopilot's own height above home. A
    waypoint's up is its altitude above home, so an origin whose altitude differs from home's
    (a survey planned from a map, flown from a hill) moves nothing the arrivals are judged by."""
    return enu_m[0], enu_m[1], p.alt_rel_m
