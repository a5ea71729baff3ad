"""Write a planned survey in the ecosystem's mission formats.

- QGroundControl ``.plan`` (JSON, file version 1, mission version 2): a NAV_TAKEOFF, a
  DO_CHANGE_SPEED, then one NAV_WAYPOINT per survey waypoint, altitudes relative to home
  (MAV_FRAME_GLOBAL_RELATIVE_ALT), and the end: NAV_RETURN_TO_LAUNCH, NAV_LAND at the last
  waypoint, or nothing (``end``); ``plannedHomePosition`` is home (AMSL); ``geoFence`` an
  inclusion circle of ``flight.max_distance_from_home_m`` about home.
- ``QGC WPL 110`` ``.waypoints`` (Mission Planner): tab-separated rows ``seq current frame command
  p1 p2 p3 p4 lat lon alt autocontinue``; row 0 is home (MAV_FRAME_GLOBAL, altitude AMSL), then
  the takeoff, the waypoints and the end as in the ``.plan`` (no geofence: the format has
  none).
- GeoJSON of the survey area (a Polygon), the route, home and the waypoints (Points,
  ``index``).

Positions are WGS84 degrees; altitudes metres (above home unless stated).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np
import numpy.typing as npt

MAV_CMD_NAV_WAYPOINT = 16
MAV_CMD_NAV_RETURN_TO_LAUNCH = 20
MAV_CMD_NAV_LAND = 21
MAV_CMD_NAV_TAKEOFF = 22
MAV_CMD_DO_CHANGE_SPEED = 178
MAV_FRAME_GLOBAL = 0
MAV_FRAME_MISSION = 2
MAV_FRAME_GLOBAL_RELATIVE_ALT = 3
QGC_FIRMWARE = {"px4": 12, "ardupilot": 3, "generic": 0}
"""QGroundControl's firmwareType values (MAV_AUTOPILOT)."""
QGC_MULTIROTOR = 2
MissionEnd = Literal["rtl", "land", "none"]


@dataclass(frozen=True, kw_only=True)
class PlannedMission:
    """A survey ready to export. ``waypoints`` (N, 3): lat_deg, lon_deg, alt_rel_m (above
    home); ``home``: lat_deg, lon_deg, alt_amsl_m; ``area`` (4, 2): the survey rectangle's
    corners as lat_deg, lon_deg; speed m/s, acceptance radius metres; ``end`` what follows
    the last waypoint; ``geofence_radius_m`` the inclusion circle about home (metres; None:
    no fence)."""

    name: str
    waypoints: npt.NDArray[np.float64]
    home: tuple[float, float, float]
    area: npt.NDArray[np.float64]
    speed_m_s: float
    acceptance_radius_m: float
    firmware: str = "px4"
    end: MissionEnd = "rtl"
    geofence_radius_m: float | None = None


def _rows(plan: PlannedMission) -> list[tuple[int, int, list[float | None], bool]]:
    """(frame, command, params p1..p7, is_position) of every item after home."""
    first = plan.waypoints[0]
    items: list[tuple[int, int, list[float | None], bool]] = [
        (MAV_FRAME_GLOBAL_RELATIVE_ALT, MAV_CMD_NAV_TAKEOFF,
         [0.0, 0.0, 0.0, None, plan.home[0], plan.home[1], float(first[2])], True),
        (MAV_FRAME_MISSION, MAV_CMD_DO_CHANGE_SPEED,
         [1.0, plan.speed_m_s, -1.0, 0.0, 0.0, 0.0, 0.0], False)]
    for lat, lon, alt in plan.waypoints:
        # p1 hold s, p2 acceptance radius m, p3 pass radius m, p4 yaw (none), lat, lon, alt
        items.append((MAV_FRAME_GLOBAL_RELATIVE_ALT, MAV_CMD_NAV_WAYPOINT,
                      [0.0, plan.acceptance_radius_m, 0.0, None, float(lat), float(lon),
                       float(alt)], True))
    last = plan.waypoints[-1]
    if plan.end == "rtl":
        items.append((MAV_FRAME_MISSION, MAV_CMD_NAV_RETURN_TO_LAUNCH,
                      [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0], False))
    elif plan.end == "land":
        # p1 abort altitude (none), p2 precision land off, p4 yaw (none), the last waypoint
        items.append((MAV_FRAME_GLOBAL_RELATIVE_ALT, MAV_CMD_NAV_LAND,
                      [0.0, 0.0, 0.0, None, float(last[0]), float(last[1]), 0.0], True))
    return items


def _geofence(plan: PlannedMission) -> dict[str, Any]:
    """QGroundControl's ``geoFence`` (version 2): one inclusion circle about home."""
    circles = [] if plan.geofence_radius_m is None else [
        {"circle": {"center": [plan.home[0], plan.home[1]], "radius": plan.geofence_radius_m},
         "inclusion": True, "version": 1}]
    return {"circles": circles, "polygons": [], "version": 2}


def qgc_plan(plan: PlannedMission) -> dict[str, Any]:
    """The QGroundControl ``.plan`` document."""
    items = []
    for jump_id, (frame, command, params, _) in enumerate(_rows(plan), start=1):
        items.append({"AMSLAltAboveTerrain": None, "Altitude": params[6],
                      "AltitudeMode": 1, "autoContinue": True, "command": command,
                      "doJumpId": jump_id, "frame": frame, "params": params,
                      "type": "SimpleItem"})
    return {
        "fileType": "Plan", "groundStation": "QGroundControl", "version": 1,
        "geoFence": _geofence(plan),
        "rallyPoints": {"points": [], "version": 2},
        "mission": {"cruiseSpeed": plan.speed_m_s, "hoverSpeed": plan.speed_m_s,
                    "firmwareType": QGC_FIRMWARE.get(plan.firmware, 0),
                    "globalPlanAltitudeMode": 1, "vehicleType": QGC_MULTIROTOR,
                    "plannedHomePosition": list(plan.home), "items": items, "version": 2},
    }


def _wpl_number(value: float | None) -> str:
    return "0" if value is None else f"{value:.8f}".rstrip("0").rstrip(".") or "0"


def wpl_110(plan: PlannedMission) -> str:
    """The ``QGC WPL 110`` text, home at row 0."""
    home = [0.0, 0.0, 0.0, 0.0, *plan.home]
    lines = ["QGC WPL 110",
             "\t".join(["0", "1", str(MAV_FRAME_GLOBAL), str(MAV_CMD_NAV_WAYPOINT),
                        *map(_wpl_number, home), "1"])]
    for seq, (frame, command, params, _) in enumerate(_rows(plan), start=1):
        lines.append("\t".join([str(seq), "0", str(frame), str(command),
                                *map(_wpl_number, params), "1"]))
    return "\n".join(lines) + "\n"


def plan_geojson(plan: PlannedMission) -> dict[str, Any]:
    """GeoJSON FeatureCollection: the survey area (Polygon), the route (LineString), home
    (AMSL) and the waypoints (Points, ``[lon_deg, lat_deg, alt_rel_m]``), in flight order."""
    ring = [[float(lon), float(lat)] for lat, lon in plan.area]
    ring.append(ring[0])
    features: list[dict[str, Any]] = [
        {"type": "Feature", "geometry": {"type": "Polygon", "coordinates": [ring]},
         "properties": {"kind": "survey_area", "name": plan.name}},
        {"type": "Feature",
         "geometry": {"type": "LineString",
                      "coordinates": [[float(w[1]), float(w[0]), float(w[2])]
                                      for w in plan.waypoints]},
         "properties": {"kind": "route"}},
        {"type": "Feature",
         "geometry": {"type": "Point", "coordinates": [plan.home[1], plan.home[0],
                                                       plan.home[2]]},
         "properties": {"kind": "home", "alt_amsl_m": plan.home[2]}}]
    for index, (lat, lon, alt) in enumerate(plan.waypoints):
        features.append({"type": "Feature",
                         "geometry": {"type": "Point",
                                      "coordinates": [float(lon), float(lat), float(alt)]},
                         "properties": {"kind": "waypoint", "index": index,
                                        "alt_rel_m": float(alt)}})
    return {"type": "FeatureCollection", "features": features}


def write_plan_files(plan: PlannedMission, out_dir: Path) -> dict[str, Path]:
    """Write ``NAME.plan``, ``NAME.waypoints`` and ``NAME.geojson`` into ``out_dir``."""
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = {"plan": out_dir / f"{plan.name}.plan",
             "waypoints": out_dir / f"{plan.name}.waypoints",
             "geojson": out_dir / f"{plan.name}.geojson"}
    paths["plan"].write_text(json.dumps(qgc_plan(plan), indent=2), encoding="utf-8")
    paths["waypoints"].write_text(wpl_110(plan), encoding="utf-8")
    paths["geojson"].write_text(json.dumps(plan_geojson(plan), indent=1), encoding="utf-8")
    return paths
