"""The survey area as a constraint: a rectangle, possibly rotated, in local ENU metres.

Estimators that know the target lies inside the survey area use it to clip their steps and to
resolve the mirror ambiguity of a straight row of anchors; the active search uses it to keep
re-planned waypoints inside. Only the horizontal (east, north) plane matters.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]

COMPASS_POINTS = ("N", "NE", "E", "SE", "S", "SW", "W", "NW")
"""Compass points clockwise from north, 45 degrees apart."""


@dataclass(frozen=True)
class AreaBox:
    """A rectangle from ``corner_enu_m`` (east, north) spanning ``width_m`` along the unit
    vector ``along`` and ``height_m`` along ``across`` (``along`` turned 90 degrees left)."""

    corner_enu_m: tuple[float, float]
    along: tuple[float, float]
    width_m: float
    height_m: float

    @staticmethod
    def from_corners(corners_enu_m: npt.ArrayLike) -> AreaBox:
        """From the four corners (4, 2) counter-clockwise, as ``area_corners_enu_m`` gives them."""
        c = np.asarray(corners_enu_m, dtype=float)[:, :2]
        edge = c[1] - c[0]
        width = float(np.hypot(*edge))
        height = float(np.hypot(*(c[3] - c[0])))
        if width <= 0 or height <= 0:
            raise ValueError("the survey area has no extent")
        along = edge / width
        return AreaBox((float(c[0, 0]), float(c[0, 1])), (float(along[0]), float(along[1])),
                       width, height)

    @property
    def across(self) -> tuple[float, float]:
        """Unit vector of the second side (``along`` turned 90 degrees counter-clockwise)."""
        return (-self.along[1], self.along[0])

    def to_local(self, points_enu_m: npt.ArrayLike) -> FloatArray:
        """(u, v) (..., 2) of points (..., >= 2): metres along and across from the corner."""
        p = np.asarray(points_enu_m, dtype=float)[..., :2] - np.asarray(self.corner_enu_m)
        return np.stack([p @ np.asarray(self.along), p @ np.asarray(self.across)], axis=-1)

    def from_local(self, uv_m: npt.ArrayLike) -> FloatArray:
        """(east, north) (..., 2) of local (u, v) coordinates."""
        uv = np.asarray(uv_m, dtype=float)
        return (np.asarray(self.corner_enu_m) + uv[..., :1] * np.asarray(self.along)
                + uv[..., 1:2] * np.asarray(self.across))

    def contains(self, points_enu_m: npt.ArrayLike, margin_m: float = 1e-6) -> npt.NDArray[
            np.bool_]:
        """True (...) where a point lies inside the rectangle (grown by ``margin_m``)."""
        uv = self.to_local(points_enu_m)
        return ((uv[..., 0] >= -margin_m) & (uv[..., 0] <= self.width_m + margin_m)
                & (uv[..., 1] >= -margin_m) & (uv[..., 1] <= self.height_m + margin_m))

    def compass_from_centre(self, points_enu_m: npt.ArrayLike) -> npt.NDArray[np.str_]:
        """The compass point (N, NE, E, ..., NW) (...) of each point seen from the centre."""
        centre = self.from_local(np.array([self.width_m / 2, self.height_m / 2]))
        offset = np.asarray(points_enu_m, dtype=float)[..., :2] - centre
        bearing = np.degrees(np.arctan2(offset[..., 0], offset[..., 1])) % 360.0
        return np.asarray(COMPASS_POINTS)[np.round(np.nan_to_num(bearing) / 45.0).astype(int)
                                          % 8]

    def clip(self, points_enu_m: npt.ArrayLike) -> FloatArray:
        """Points (..., k) with their (east, north) moved to the nearest point of the rectangle;
        other columns (up) are kept."""
        p = np.array(points_enu_m, dtype=float)
        uv = self.to_local(p)
        uv = np.stack([np.clip(uv[..., 0], 0.0, self.width_m),
                       np.clip(uv[..., 1], 0.0, self.height_m)], axis=-1)
        p[..., :2] = self.from_local(uv)
        return p
