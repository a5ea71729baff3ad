"""Mission planning: the parallel-track survey pattern in local ENU metres."""

from companion.mission.pattern import (
    StartCorner,
    SurveyArea,
    area_corners_enu_m,
    flight_distance_m,
    parallel_track_enu_m,
    target_grid_enu_m,
)

__all__ = [
    "StartCorner",
    "SurveyArea",
    "area_corners_enu_m",
    "flight_distance_m",
    "parallel_track_enu_m",
    "target_grid_enu_m",
]
