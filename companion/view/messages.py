"""What the page receives: one JSON message per followed log line, and the follower's status.

A message is the line's own fields (``kind`` included) with its ``line`` number, plus what the
page would otherwise have to compute, computed here once with the code the analysis uses:

- after the header, a ``plan`` message: the survey rectangle's corners and the planned survey
  waypoints (ENU metres, :func:`companion.mission.parallel_track_enu_m`), theta (metres), for
  the simulated radio the emitter's true position (ENU metres), and the origin (WGS84 degrees)
  with the ENU metres per degree of longitude and latitude there
  (:func:`companion.geo.metres_per_degree`), with which the page places map tiles;
- on an estimate with a covariance, ``ellipse_95``: the semi-axes (metres) and the major axis's
  bearing (degrees clockwise from north) of its 95 % ellipse
  (:func:`companion.localization.circular_error.ellipse`); with a position, ``mgrs``: its MGRS
  grid reference at 1 m (:func:`companion.result.mgrs_reference`, as the result line gives it).

Positions stay in the mission's ENU frame (metres about the header's ``origin``), as logged.
"""

from __future__ import annotations

import json
from typing import Any

from companion.config import parse_mission
from companion.errors import ConfigError
from companion.geo import GeoOrigin, metres_per_degree
from companion.localization.circular_error import ellipse
from companion.mission import area_corners_enu_m, parallel_track_enu_m
from companion.result import mgrs_reference
from companion.view.follower import FollowState, Line


def line_messages(line: Line) -> list[dict[str, Any]]:
    """The page's messages of one followed line (two for the header: it and the plan)."""
    message = {**line.data, "line": line.number}
    if line.kind == "header":
        return [message, plan_message(line.data)]
    if line.kind == "estimate":
        message["ellipse_95"] = _ellipse(line.data.get("covariance_m2"))
        message["mgrs"] = _mgrs(line.data.get("lat_deg"), line.data.get("lon_deg"))
    return [message]


def _mgrs(lat_deg: Any, lon_deg: Any) -> str | None:
    try:
        return mgrs_reference(float(lat_deg), float(lon_deg))
    except (TypeError, ValueError):  # no position (None)
        return None


def plan_message(header: dict[str, Any]) -> dict[str, Any]:
    """The survey and its planned waypoints from the header's mission (ENU metres); empty
    lists, with ``problem`` saying why, when the header's mission does not validate."""
    try:
        mission = parse_mission(header.get("mission"), "header.mission")
    except ConfigError as e:
        return {"kind": "plan", "survey_enu_m": [], "waypoints_enu_m": [], "problem": str(e)}
    area = mission.survey.area()
    radio = mission.radio
    origin = header.get("origin") or {}
    geo: dict[str, Any] = {}
    try:
        at = GeoOrigin(lat_deg=float(origin["lat_deg"]), lon_deg=float(origin["lon_deg"]),
                       alt_m=float(origin.get("alt_m") or 0.0))
        geo = {"origin_deg": [at.lat_deg, at.lon_deg],
               "metres_per_deg": list(metres_per_degree(at))}
    except (KeyError, TypeError, ValueError):
        pass  # no map tiles for a header without an origin
    return {"kind": "plan", **geo,
            "name": mission.name,
            "survey_enu_m": area_corners_enu_m(area).tolist(),
            "waypoints_enu_m": parallel_track_enu_m(area, mission.flight.altitude_m)[:, :2]
            .tolist(),
            "threshold_m": mission.localization.threshold_m,
            "true_target_enu_m": (list(radio.simulated_target_enu_m[:2])
                                  if radio.driver == "simulated" else None)}


def _ellipse(covariance: Any) -> dict[str, float] | None:
    if covariance is None:
        return None
    try:
        e = ellipse(covariance)
    except (TypeError, ValueError):
        return None
    return None if e is None else {"semi_major_m": e.semi_major_m,
                                   "semi_minor_m": e.semi_minor_m,
                                   "major_bearing_deg": e.major_bearing_deg}


def status_message(state: FollowState, path: str) -> dict[str, Any]:
    """The follower's state as the page shows it: lines read, damaged lines (count and the
    first numbers), whether an unterminated last line is waiting, whether the file exists."""
    return {"kind": "status", "path": path, "lines": state.lines,
            "damaged": len(state.damaged), "damaged_lines": state.damaged[:20],
            "partial": state.partial, "exists": state.exists}


def encode(message: dict[str, Any]) -> str:
    """One message as compact JSON (NaN never appears: the log wrote null)."""
    return json.dumps(message, separators=(",", ":"), allow_nan=False)
