"""Parallel-track (boustrophedon, "lawnmower") survey pattern in local ENU metres.

The survey area is a rectangle ``width_m`` along the tracks by ``height_m`` across them. In the
unrotated frame the tracks run east, the area spans [0, width] x [0, height] from the ENU origin
(its south-west corner), and ``start_corner`` picks where the first track begins. The pattern is
then rotated about the origin so the tracks run along ``heading_deg`` (compass degrees, clockwise
from north; 90 = east, the unrotated case). Waypoints are evenly spaced, no further apart than
the requested spacing, and include both ends of every track.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]
StartCorner = Literal["south-west", "south-east", "north-west", "north-east"]


@dataclass(frozen=True, kw_only=True)
class SurveyArea:
    """The rectangle to survey and how the tracks cover it (metres, compass degrees)."""

    width_m: float
    height_m: float
    track_spacing_m: float
    waypoint_spacing_m: float
    heading_deg: float = 90.0
    start_corner: StartCorner = "south-west"


def _evenly(length_m: float, spacing_m: float) -> FloatArray:
    """Positions 0..length at most ``spacing_m`` apart, both ends included."""
    count = max(1, math.ceil(length_m / spacing_m - 1e-9)) + 1 if length_m > 0 else 1
    return np.linspace(0.0, length_m, count)


def _rotate(east_m: FloatArray, north_m: FloatArray, heading_deg: float) -> FloatArray:
    """Rotate unrotated-frame points (tracks east) so the tracks run along ``heading_deg``."""
    theta = math.radians(heading_deg - 90.0)
    c, s = math.cos(theta), math.sin(theta)
    return np.stack([east_m * c + north_m * s, -east_m * s + north_m * c], axis=-1)


def parallel_track_enu_m(area: SurveyArea, altitude_m: float) -> FloatArray:
    """Waypoints (N, 3) of the parallel-track pattern, ENU metres, ``altitude_m`` up."""
    along = _evenly(area.width_m, area.waypoint_spacing_m)
    across = _evenly(area.height_m, area.track_spacing_m)
    if area.start_corner in ("north-west", "north-east"):
        across = across[::-1]
    first_eastward = area.start_corner in ("south-west", "north-west")
    east, north = [], []
    for track, y in enumerate(across):
        eastward = (track % 2 == 0) == first_eastward
        xs = along if eastward else along[::-1]
        east.append(xs)
        north.append(np.full_like(xs, y))
    xy = _rotate(np.concatenate(east), np.concatenate(north), area.heading_deg)
    return np.column_stack([xy, np.full(len(xy), float(altitude_m))])


def area_corners_enu_m(area: SurveyArea) -> FloatArray:
    """The survey rectangle's corners (4, 2), ENU metres, counter-clockwise from the origin."""
    w, h = area.width_m, area.height_m
    return _rotate(np.array([0.0, w, w, 0.0]), np.array([0.0, 0.0, h, h]), area.heading_deg)


def target_grid_enu_m(area: SurveyArea, per_side: int, up_m: float = 0.0) -> FloatArray:
    """A ``per_side`` x ``per_side`` grid of targets (T, 3) spanning the area, ENU metres.

    The paper's 11 x 11 grid over 300 x 300 m puts targets every 30 m, on the flight lines.
    """
    u = np.linspace(0.0, area.width_m, per_side)
    v = np.linspace(0.0, area.height_m, per_side)
    uu, vv = np.meshgrid(u, v, indexing="xy")
    xy = _rotate(uu.ravel(), vv.ravel(), area.heading_deg)
    return np.column_stack([xy, np.full(len(xy), float(up_m))])


def flight_distance_m(waypoints_enu_m: FloatArray) -> FloatArray:
    """Path length flown from the first waypoint to each waypoint (N,), metres (3D legs)."""
    legs = np.linalg.norm(np.diff(waypoints_enu_m, axis=0), axis=1)
    return np.concatenate([[0.0], np.cumsum(legs)])
