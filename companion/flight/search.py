"""The flight side of the search: which waypoints the vehicle is asked to fly, and when to change.

A :class:`Segment` is the list of waypoints the vehicle flies now (the uploaded mission in
mission control, the gotos in guided control). :class:`SearchPlan` starts with the whole
lawnmower and, in active search, follows the rules of :mod:`companion.search.active` after each
measurement: it may return a new segment (the pattern, or the rest of the lawnmower after a
fallback) with the event to log. Positions are local ENU metres about the mission origin.

Field-log waypoint indices: lawnmower waypoints keep 0..N-1, pattern waypoints are N..N+K-1,
so every index names one planned point. ``flight_distance_m`` is the length of the planned
sequence actually taken (lawnmower prefix, transit, pattern, transit, lawnmower rest), metres.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from companion.flight.localizer import LiveEstimate
from companion.geo import GeoOrigin, enu_to_wgs84
from companion.localization.area import AreaBox
from companion.result import region_text
from companion.search import ActiveSearch, Pattern, left_pattern, plan_pattern, should_replan

FloatArray = npt.NDArray[np.float64]


@dataclass(eq=False)
class Segment:
    """Waypoints to fly in order: their field-log ``indices``, ``enu_m`` (M, 3: east and north
    metres about the origin, up the altitude above home they are flown at) and the planned
    ``distance_m`` (M,) along the whole sequence flown so far. ``since_s`` (monotonic seconds):
    positions recorded before it cannot be this segment's arrivals. ``announced``: arrivals
    queued so far; ``consumed``: arrivals taken by the measurement loop (in observe control
    they come in the pilot's order, so the last waypoint is not the end). ``synced``: the
    vehicle's mission progress describes this segment (false between a mid-flight upload and
    the first progress report of the new mission). ``started``: the vehicle was told to fly
    this segment's mission (a HOLD before that is the upload's, not this mission's end).
    ``ended_s`` (monotonic seconds): when the autopilot said it finished flying this segment
    (None: not yet); every waypoint is then announced, and after a radio timeout the readings
    left are not waited for."""

    indices: list[int]
    enu_m: FloatArray
    distance_m: FloatArray
    since_s: float
    announced: int = 0
    consumed: int = 0
    synced: bool = True
    started: bool = False
    ended_s: float | None = None

    def __len__(self) -> int:
        return len(self.indices)


def segment(indices: list[int], enu_m: FloatArray, from_enu_m: FloatArray | None,
            from_distance_m: float, since_s: float, synced: bool = True) -> Segment:
    """A segment whose planned distance continues from ``from_enu_m`` (None: it is the start)."""
    points = enu_m if from_enu_m is None else np.vstack([from_enu_m[None, :], enu_m])
    steps = np.linalg.norm(np.diff(points, axis=0), axis=1)
    distance = np.concatenate([[0.0], np.cumsum(steps)]) if from_enu_m is None else np.cumsum(
        steps)
    return Segment(indices=indices, enu_m=enu_m, distance_m=from_distance_m + distance,
                   since_s=since_s, synced=synced)


@dataclass(frozen=True)
class Change:
    """A new segment to fly and the event that explains it."""

    segment: Segment
    event: str
    detail: dict[str, Any]
    console: str


class SearchPlan:
    """The state machine of one flight: survey, then (active search) pattern, maybe fallback.

    ``params`` None is the plain lawnmower: no change ever.
    """

    def __init__(self, lawnmower_enu_m: FloatArray, params: ActiveSearch | None, area: AreaBox,
                 altitude_m: float, home_enu_m: FloatArray, geofence_m: float,
                 origin: GeoOrigin, now_s: float, min_spread_m: float) -> None:
        self.lawnmower_enu_m = lawnmower_enu_m
        self.min_spread_m = min_spread_m  # anchors closer to one line give no re-plan
        self.params, self.area, self.altitude_m = params, area, altitude_m
        self.home_enu_m, self.geofence_m, self.origin = home_enu_m, geofence_m, origin
        self.phase = "survey"
        self.pattern: Pattern | None = None
        self.pattern_outside: str | None = None
        """The compass point of a pattern planned outside the survey (None: inside)."""
        self._last_lawnmower_index = -1  # the last lawnmower waypoint flown before the pattern
        self.segment = segment(list(range(len(lawnmower_enu_m))), lawnmower_enu_m, None, 0.0,
                               now_s)

    @property
    def planned_waypoints(self) -> int:
        """Field-log waypoint indices in use: N, or N + K once a pattern is planned."""
        extra = 0 if self.pattern is None else len(self.pattern.waypoints_enu_m)
        return len(self.lawnmower_enu_m) + extra

    @property
    def skipped_waypoints(self) -> int:
        """Lawnmower waypoints the search meant not to fly: those after the last one flown before
        the pattern, until a fallback flies them after all (0 for the plain lawnmower)."""
        if self.pattern is None or self.phase == "fallback":
            return 0
        return len(self.lawnmower_enu_m) - (self._last_lawnmower_index + 1)

    def after_measurement(self, position: int, primary: LiveEstimate, measurement_index: int,
                          now_s: float, flown: int | None = None) -> Change | None:
        """Apply the rules after the measurement at ``position`` of the current segment.
        ``flown`` (default ``position``): the last waypoint of the segment the vehicle has
        passed by now, where a new segment continues from (the estimators run behind the
        measurements, so the vehicle may be a waypoint or two further on)."""
        if self.params is None:
            return None
        flown = position if flown is None else max(flown, position)
        estimate = primary.step.estimate_enu_m
        index = self.segment.indices[position]
        distance = float(self.segment.distance_m[flown])
        here = self.segment.enu_m[flown]
        if self.phase == "survey":
            # the honest 95 % radius, never the CRLB (a floor): localization.uncertainty
            if not bool(should_replan(primary.radius95_m, self.params,
                                      estimate_enu_m=estimate, area=self.area,
                                      misfit=primary.misfit, readings=primary.readings,
                                      off_line=primary.anchor_spread_m >= self.min_spread_m,
                                      outside=primary.outside is not None)):
                return None
            return self._replan(position, flown, estimate, primary, measurement_index, now_s)
        if self.phase == "pattern" and self.pattern is not None and bool(
                left_pattern(estimate, self.pattern,
                             None if self.pattern_outside else self.area, self.params)):
            self.phase = "fallback"
            rest = list(range(self._last_lawnmower_index + 1, len(self.lawnmower_enu_m)))
            new = segment(rest, self.lawnmower_enu_m[rest], here, distance, now_s, synced=False)
            gap = float(np.hypot(*(estimate[:2] - self.pattern.centre_enu_m[:2])))
            detail = {"measurement_index": measurement_index, "waypoint_index": index,
                      "last_flown_waypoint_index": self.segment.indices[flown],
                      "estimate_enu_m": _floats(estimate), "distance_from_centre_m": gap,
                      "inside_area": bool(self.area.contains(estimate)),
                      "resume_waypoint_index": rest[0] if rest else None,
                      "waypoints_left": len(rest),
                      "flight_distance_m": float(self.segment.distance_m[position])}
            line = (f"search: estimate left the pattern ({gap:.0f} m from its centre); "
                    f"flying the rest of the lawnmower ({len(rest)} waypoints)")
            return Change(new, "search_fallback", detail, line)
        return None

    def _replan(self, position: int, flown: int, estimate: FloatArray, primary: LiveEstimate,
                measurement_index: int, now_s: float) -> Change:
        """The pattern around ``estimate``, the estimate after the measurement at ``position``,
        flown on from waypoint ``flown`` of the lawnmower."""
        assert self.params is not None
        covariance = (np.full((2, 2), np.nan) if primary.covariance_m2 is None
                      else primary.covariance_m2)
        here = self.segment.enu_m[flown]
        self.pattern_outside = primary.outside
        pattern = plan_pattern(estimate, covariance, here, self.altitude_m,
                               None if primary.outside else self.area, self.params,
                               self.home_enu_m, self.geofence_m)
        self.pattern, self.phase = pattern, "pattern"
        trigger = self.segment.indices[position]
        self._last_lawnmower_index = self.segment.indices[flown]
        distance = float(self.segment.distance_m[flown])
        first = len(self.lawnmower_enu_m)
        wp = pattern.waypoints_enu_m
        indices = list(range(first, first + len(wp)))
        new = segment(indices, wp, here, distance, now_s, synced=False)
        geo = enu_to_wgs84(np.column_stack([wp[:, :2], np.zeros(len(wp))]), self.origin)
        detail = {
            "measurement_index": measurement_index, "waypoint_index": trigger,
            "last_flown_waypoint_index": self._last_lawnmower_index,
            "predicted_error_m": primary.predicted_error_m,
            "trigger_error_m": self.params.trigger_error_m,
            "radius95_m": primary.radius95_m, "crlb_m": primary.crlb_m,
            "predicted_by": primary.predicted_by, "outside": primary.outside,
            "misfit": primary.misfit, "readings": primary.readings,
            "anchor_spread_m": primary.anchor_spread_m,
            "estimate_enu_m": _floats(estimate),
            "covariance_m2": [_floats(row) for row in covariance],
            "axes_enu": [_floats(a) for a in pattern.axes_enu],
            "sigmas_m": _floats(pattern.sigmas_m), "half_legs_m": _floats(pattern.half_legs_m),
            "first_waypoint_index": first,
            "waypoints_enu_m": [_floats(p) for p in wp],
            "waypoints_wgs84": [[float(g[0]), float(g[1]), self.altitude_m] for g in geo],
            "flight_distance_m": float(self.segment.distance_m[position]),
            "pattern_length_m": float(new.distance_m[-1] - distance),
        }
        where = ("" if primary.outside is None
                 else f" {region_text('outside', primary.outside, primary.beyond_m)}")
        line = (f"search: re-planned at wp {trigger + 1} (r95 "
                f"{primary.radius95_m:.1f} m < {self.params.trigger_error_m:g} m, crlb "
                f"{primary.crlb_m if primary.crlb_m is not None else math.nan:.1f} m): "
                f"{len(wp)} waypoints around ({estimate[0]:.1f}, {estimate[1]:.1f}){where}, "
                f"half-legs {pattern.half_legs_m[0]:.0f} and {pattern.half_legs_m[1]:.0f} m")
        return Change(new, "search_replanned", detail, line)

    def change(self, new: Segment) -> None:
        """Fly ``new`` from now on."""
        self.segment = new


def _floats(values: npt.ArrayLike) -> list[float | None]:
    """A JSON-ready list: floats, None where not finite."""
    return [float(v) if math.isfinite(v) else None for v in np.asarray(values, dtype=float)]
