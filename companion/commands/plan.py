"""``companion plan``: write the survey as QGroundControl, Mission Planner and GeoJSON files."""

from __future__ import annotations

import argparse
from pathlib import Path

from companion.commands._common import mission_home

NAME = "plan"
HELP = "write the survey as a QGroundControl .plan, a QGC WPL 110 .waypoints and GeoJSON"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("mission", help="mission YAML file, e.g. missions/paper.yaml")
    parser.add_argument("--out", type=Path, default=Path("out/plan"),
                        help="output directory (default out/plan)")
    parser.add_argument("--home", help="vehicle home LAT,LON,ALT (default: the mission origin; "
                                       "required when the origin is the vehicle's home)")
    parser.add_argument("--firmware", choices=["px4", "ardupilot"], default="px4",
                        help="firmwareType recorded in the .plan (default px4)")
    parser.add_argument("--end", choices=["rtl", "land", "none"], default="rtl",
                        help="after the last waypoint: return to launch (default), land "
                             "there, or nothing (the autopilot's own mission-end behaviour)")


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from companion.config import load_mission
    from companion.flight.waypoints import plan_waypoints, resolve_origin
    from companion.geo import enu_to_wgs84, wgs84_to_enu
    from companion.mission import area_corners_enu_m, flight_distance_m
    from companion.mission.export import PlannedMission, write_plan_files

    mission = load_mission(args.mission)
    home = mission_home(mission, args.home)
    origin = resolve_origin(mission, home)
    enu, waypoints = plan_waypoints(mission, origin, home)
    corners = area_corners_enu_m(mission.survey.area())
    area = enu_to_wgs84(np.column_stack([corners, np.zeros(len(corners))]), origin)[:, :2]
    plan = PlannedMission(
        name=mission.name,
        waypoints=np.array([[w.lat_deg, w.lon_deg, w.alt_rel_m] for w in waypoints]),
        home=(home.lat_deg, home.lon_deg, home.alt_amsl_m), area=area,
        speed_m_s=mission.flight.speed_m_s,
        acceptance_radius_m=mission.flight.acceptance_radius_m, firmware=args.firmware,
        end=args.end, geofence_radius_m=mission.flight.max_distance_from_home_m)
    paths = write_plan_files(plan, args.out)
    length_m = float(flight_distance_m(enu)[-1])
    home_enu = wgs84_to_enu(home.lat_deg, home.lon_deg, origin.alt_m, origin)[:2]
    transit_m = float(np.hypot(*(enu[0, :2] - home_enu)) + np.hypot(*(enu[-1, :2] - home_enu)))
    speed = mission.flight.speed_m_s
    print(f"{len(waypoints)} waypoints, survey {length_m:.0f} m + transit {transit_m:.0f} m "
          f"from and to home, about {(length_m + transit_m) / speed / 60:.1f} min at "
          f"{speed:g} m/s (climb, turns and landing not included)")
    print("wrote " + ", ".join(str(p) for p in paths.values()))
    return 0
