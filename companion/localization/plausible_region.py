"""Whether an estimate's 95 % region is bounded by the survey's data, and what to say if not.

A stated 95 % region (an ellipse of a covariance, or a circle of a radius) is a promise only
where the readings close the likelihood around the estimate. Where they do not (the emitter
beyond the survey's edge: the field is then a near-plane over the survey, and the fit's
curvature gives an ellipse of 100 km; or too few anchors, all on one side), the region runs out
along the flat direction and a circle of that size is of no use to a team. So every estimate
is called against the survey's *domain*, the survey rectangle grown by ``reach_m`` on every
side (:meth:`SurveyDomain.around`: half the survey's longer side, at least ``MIN_REACH_M``,
never past the geofence):

- ``implausible``: the estimate lies more than ``far_m`` beyond the survey (the geofence's
  radius, else ``FAR_M`` or twice the longer side: a fit run away, 155-468 km away on a 300 m
  survey); it is no fix.
- ``outside``: the estimator found the emitter outside the survey (ML-CH's likelihood-ratio
  test), or the whole region lies beyond one side, or the region leaves the domain through a
  side the estimate lies beyond or within ``EDGE_BAND_FRACTION`` of the shorter side of: the
  emitter is at or beyond that edge. ``towards`` is the compass point, ``beyond_m`` the least
  distance beyond the edge the region allows (0: it reaches back to the edge). An estimator
  that tests outside itself (ML-CH held to the area, whose edge fits are tested) is not
  second-guessed so: its edge fit with a region running out is ``unbounded``.
- ``unbounded``: the region leaves the domain elsewhere (the anchors do not yet surround the
  emitter); ``towards`` is where it runs out: the way to fly.
- ``bounded``: the region lies in the domain; the radius stands.

Only a bounded region (or an outside one that is itself bounded) keeps its radius: the others
state none, so no circle larger than the domain is ever drawn or printed. Frames: ENU metres.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
import numpy.typing as npt

from companion.localization.area import COMPASS_POINTS, AreaBox

FloatArray = npt.NDArray[np.float64]

Region = Literal["bounded", "outside", "unbounded", "implausible"]
CHI2_2_95 = 5.991
"""The 95 % point of chi^2 with 2 degrees of freedom: a covariance's 95 % ellipse."""
MIN_REACH_M = 200.0
"""The domain reaches at least this far beyond the survey's edge (metres): emitters 50-200 m
outside are still placed (as ``outside``), not called implausible."""
REACH_FRACTION = 0.5
"""The domain's reach as a fraction of the survey's longer side (if more than the minimum)."""
FAR_M = 1000.0
"""Without a geofence, an estimate farther than this (or twice the survey's longer side)
beyond the survey is implausible (metres)."""
EDGE_BAND_FRACTION = 0.1
"""An estimate within this fraction of the survey's shorter side from an edge is at it."""


@dataclass(frozen=True)
class RegionCall:
    """What an estimate's 95 % region says: ``region``; ``towards`` a compass point (N ... NW)
    for ``outside``, ``unbounded`` and ``implausible``; ``beyond_m`` for ``outside``: the
    least distance beyond the edge the region allows (metres); ``keeps_radius``: whether the
    stated radius stands."""

    region: Region
    towards: str | None = None
    beyond_m: float | None = None
    keeps_radius: bool = True


BOUNDED = RegionCall("bounded")


@dataclass(frozen=True)
class SurveyDomain:
    """The survey rectangle ``area`` (ENU metres), how far beyond it (``reach_m``) a stated
    region may reach and still be bounded by the survey's data, and how far (``far_m``) an
    estimate may lie and still be a fix."""

    area: AreaBox
    reach_m: float
    far_m: float

    @staticmethod
    def around(area: AreaBox, fence_m: float | None = None) -> SurveyDomain:
        """The domain of ``area``: reach half its longer side, at least ``MIN_REACH_M``, at
        most ``fence_m`` (the geofence's radius, metres; None: no cap), which is also
        ``far_m`` (without it: ``FAR_M`` or twice the longer side)."""
        longer = max(area.width_m, area.height_m)
        reach = max(MIN_REACH_M, REACH_FRACTION * longer)
        if fence_m is None:
            return SurveyDomain(area, reach, max(FAR_M, 2.0 * longer))
        return SurveyDomain(area, min(reach, fence_m), fence_m)

    def _sides(self) -> tuple[FloatArray, FloatArray]:
        """The area's outward unit normals (4, 2) (east, north) and each side's offset (4,):
        the area is {p: normals @ p <= offsets}."""
        a = self.area
        along, across = np.asarray(a.along), np.asarray(a.across)
        corner = np.asarray(a.corner_enu_m)
        normals = np.stack([-along, along, -across, across])
        offsets = np.array([-along @ corner, along @ corner + a.width_m,
                            -across @ corner, across @ corner + a.height_m])
        return normals, offsets

    def call(self, estimate_enu_m: npt.ArrayLike, covariance_m2: npt.ArrayLike | None,
             radius_95_m: float | None, outside_towards: str | None = None,
             tested: bool = False) -> RegionCall:
        """Call the estimate's 95 % region (the ellipse of ``covariance_m2`` (2, 2), m^2, or
        else the circle of ``radius_95_m``) against the domain (module docstring);
        ``outside_towards`` is the estimator's own outside call, if it made one, and
        ``tested`` whether it tests outside at all."""
        centre = np.asarray(estimate_enu_m, dtype=float)[:2]
        if not np.isfinite(centre).all():
            return BOUNDED
        normals, offsets = self._sides()
        beyond = normals @ centre - offsets  # > 0: beyond that side
        if beyond.max() > self.far_m:
            return RegionCall("implausible", _towards(normals, beyond), keeps_radius=False)
        half = _half_widths(normals, covariance_m2, radius_95_m)
        if half is None:  # no region: the estimate alone says where it lies
            if outside_towards is None and beyond.max() <= 0:
                return BOUNDED
            return RegionCall("outside", outside_towards or _towards(normals, beyond),
                              max(float(beyond.max()), 0.0))
        exceed = beyond + half - self.reach_m  # > 0: the region leaves the domain there
        bounded = not (exceed > 0).any()
        clear = beyond - half  # > 0: the whole region lies beyond that side
        least_beyond = max(float(clear.max()), 0.0)
        if outside_towards is not None or least_beyond > 0:
            towards = outside_towards or _towards(normals, clear)
            return RegionCall("outside", towards, least_beyond, keeps_radius=bounded)
        if bounded:
            return BOUNDED
        band = EDGE_BAND_FRACTION * min(self.area.width_m, self.area.height_m)
        at_edge = (exceed > 0) & (beyond >= -band)  # leaving through the edge it is at
        if at_edge.any() and not tested:
            return RegionCall("outside", _towards(normals, np.where(at_edge, beyond + band, 0.0)),
                              least_beyond, keeps_radius=False)
        return RegionCall("unbounded", _towards(normals, exceed), keeps_radius=False)


def _half_widths(normals: FloatArray, covariance_m2: npt.ArrayLike | None,
                 radius_95_m: float | None) -> FloatArray | None:
    """How far the 95 % region reaches from its centre along each normal (metres): the
    ellipse's support sqrt(5.991 n^T C n), else the radius; None without either."""
    if covariance_m2 is not None:
        cov = np.asarray(covariance_m2, dtype=float)[:2, :2]
        if np.isfinite(cov).all():
            reach = np.einsum("ki,ij,kj->k", normals, cov, normals)
            return np.sqrt(CHI2_2_95 * np.maximum(reach, 0.0))
    if radius_95_m is not None and math.isfinite(radius_95_m):
        return np.full(len(normals), float(radius_95_m))
    return None


def _towards(normals: FloatArray, amount: FloatArray) -> str:
    """Where the sides with a positive ``amount`` (4,) face: the compass point of their
    normals (4, 2) weighted by it, ``W and E`` (``S and N``) for two opposite sides, ``every
    side`` for all four."""
    out = amount > 0
    if out.all():
        return "every side"
    if (out[0] and out[1]) or (out[2] and out[3]):
        return " and ".join(_compass(normals[k]) for k in range(4) if out[k])
    return _compass(normals[out].T @ amount[out])


def _compass(direction_en: FloatArray) -> str:
    """The compass point (N, NE, ..., NW) of an (east, north) direction."""
    bearing = math.degrees(math.atan2(float(direction_en[0]), float(direction_en[1]))) % 360.0
    return COMPASS_POINTS[round(bearing / 45.0) % 8]
