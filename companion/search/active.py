"""Active search: a short pattern around the estimate instead of the rest of the lawnmower.

All positions are local ENU metres about the mission origin; every function is batched over
leading axes ``...`` (a live flight calls it with none, the simulation with (targets, trials)).

The rules (the same in ``companion fly`` and ``companion simulate``):

1. **Survey.** Fly the lawnmower and measure at each of its waypoints. After each survey
   measurement, if no re-plan has happened yet and :func:`should_replan` holds for the primary
   estimate's stated 95 % radius (``localization.uncertainty``: the posterior of every reading
   about the fresh or held estimate, or ML-CH's own covariance; ``companion fly`` reads it as
   ``LiveEstimate.radius95_m``, ``companion simulate`` from the same functions in
   ``companion/simulate/active/primary.py``) and the estimate lies inside the survey area (or
   the estimator found it outside: then the pattern goes there, bounded by the geofence
   alone), plan with :func:`plan_pattern` from that measurement's waypoint (its planned
   position), around the primary estimate, with the matrix behind that radius (the
   posterior's mean-square error matrix about the estimate, or ML-CH's covariance; zeros
   without shadowing). The estimate must also explain every reading so far
   (:func:`explains_readings` of ``localization.ml.misfit``), and the anchors so far must not
   lie on one line (spread about their best-fit line at least
   ``localization.min_anchor_spread_m``; no radius is stated before). Where no new radius is
   stated (ML-CH's held fix, a singular sandwich) the last one stands, with its matrix. At
   most one re-plan per flight; lawnmower waypoints after the trigger
   are not measured (a flight drops arrivals the vehicle made while the new plan was sent).
2. **Pattern.** Fly the pattern's ``2 * leg_points`` waypoints in order, measuring at each; the
   localizer keeps every anchor (lawnmower prefix + pattern). After each pattern measurement, if
   :func:`left_pattern` holds for the primary estimate, fall back. The search ends at the
   last pattern waypoint (measured, unless its reading failed).
3. **Fallback.** Fly the rest of the lawnmower, from the first lawnmower waypoint not yet flown
   to its end, measuring at each; no second re-plan. The search ends with the lawnmower.

The flight distance of a measurement is the length of the planned sequence up to its waypoint:
lawnmower 0..trigger, straight to the first pattern waypoint, along the pattern, and after a
fallback straight from the last pattern waypoint measured to the lawnmower waypoint after the
trigger and on to the end.

Why the legs have these sizes: the Fisher information of one anchor about the horizontal target
position is proportional to r^2 / (r^2 + h^2)^2 (r the horizontal offset, h the height above the
target), which peaks at r = h. A leg shorter than h wastes flight, and a point right over the
target tells nothing about the horizontal position by itself, so each half-leg is at least h
(``min_half_leg_m`` None) and otherwise spans ``uncertainty_sigmas`` standard deviations of the
estimate along that axis, up to ``max_half_leg_m``. With an odd ``leg_points`` each leg has one
point over the estimate: the closest-approach pass.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from companion.localization.area import AreaBox

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]

_EAST_NORTH = np.eye(2)


@dataclass(frozen=True, kw_only=True)
class ActiveSearch:
    """Parameters of the active search.

    ``trigger_error_m``: re-plan once the primary estimate's stated 95 % radius is below
    this (metres). ``leg_points``: waypoints per leg (two legs).
    ``uncertainty_sigmas``: half-leg in standard deviations of the estimate along the leg.
    ``min_half_leg_m``: the floor of a half-leg (metres); None means the flight altitude above
    the target. ``max_half_leg_m``: the ceiling (metres), also the half-leg along east and
    north when the covariance is unusable.
    ``fallback_factor``: the estimate has left the pattern when it is farther than this times
    the longer half-leg from the estimate the pattern was planned around.
    """

    trigger_error_m: float = 45.0
    leg_points: int = 41
    uncertainty_sigmas: float = 4.0
    min_half_leg_m: float | None = None
    max_half_leg_m: float = 150.0
    fallback_factor: float = 1.0

    def __post_init__(self) -> None:
        if self.leg_points < 2:
            raise ValueError(f"leg_points: must be >= 2, got {self.leg_points}")
        if not self.max_half_leg_m > 0:
            raise ValueError(f"max_half_leg_m: must be > 0, got {self.max_half_leg_m}")
        if self.min_half_leg_m is not None and not self.min_half_leg_m >= 0:
            raise ValueError(f"min_half_leg_m: must be >= 0, got {self.min_half_leg_m}")

    @property
    def waypoint_count(self) -> int:
        """K, the waypoints of every pattern (fixed, so a batch of patterns is one array)."""
        return 2 * self.leg_points


@dataclass(frozen=True)
class Pattern:
    """A planned pattern (batched over ``...``), legs in flight order.

    ``waypoints_enu_m`` (..., K, 3): the waypoints to fly, first leg then second, up =
    the flight altitude. ``centre_enu_m`` (..., 3): the estimate it was planned around.
    ``axes_enu`` (..., 2, 2): unit (east, north) direction of leg 0 and leg 1 before clipping.
    ``half_legs_m`` (..., 2): half-length of each leg before clipping. ``sigmas_m`` (..., 2):
    standard deviation of the estimate along each leg's axis (NaN when the covariance was
    unusable and the legs run east and north). Every field is NaN where the estimate was.
    """

    waypoints_enu_m: FloatArray
    centre_enu_m: FloatArray
    axes_enu: FloatArray
    half_legs_m: FloatArray
    sigmas_m: FloatArray


MISFIT_SIGMAS = 3.0
"""An estimate explains the readings when their mean squared dB residual (in sigma^2) is within
this many standard deviations of its expectation 1: at most 1 + MISFIT_SIGMAS sqrt(2 / n)."""


def explains_readings(misfit: npt.ArrayLike, readings: npt.ArrayLike) -> BoolArray:
    """True (...) where ``misfit`` (``localization.ml.misfit``) of ``readings`` readings is
    plausible for the true position; NaN is False."""
    n = np.maximum(np.asarray(readings, dtype=float), 1.0)
    with np.errstate(invalid="ignore"):
        return np.asarray(np.asarray(misfit, dtype=float) <= 1.0 + MISFIT_SIGMAS * np.sqrt(2 / n))


def should_replan(predicted_error_m: npt.ArrayLike | None, params: ActiveSearch, *,
                  estimate_enu_m: npt.ArrayLike | None = None,
                  area: AreaBox | None = None, misfit: npt.ArrayLike | None = None,
                  readings: npt.ArrayLike | None = None,
                  off_line: npt.ArrayLike | None = None,
                  outside: npt.ArrayLike | None = None) -> BoolArray:
    """True (...) where the stated error (metres; the flight and the Monte Carlo pass the 95 %
    radius) is below ``params.trigger_error_m``; NaN, inf and None are False. With
    ``estimate_enu_m`` (..., 3) and ``area``, also requires the estimate inside the area (rule
    1: no pattern around an estimate outside the survey), except where ``outside`` (...) is
    True: the estimator itself found the emitter outside the survey (ML-CH's likelihood-ratio
    test), and the pattern goes there, within the geofence (:func:`plan_pattern` with
    ``area`` None). With ``misfit`` and ``readings``, also requires the estimate to explain
    the readings (:func:`explains_readings`): the CRLB at a wrong estimate can be small (a fix
    clipped into the far corner of the area sits close to the anchors), and a pattern there
    never finds the emitter. With ``off_line``, also requires it True: the anchors flown so
    far do not lie on one line. Along the first track a far target's position is an
    extrapolation the CRLB does not capture (three anchors of a straight row put a target
    300 m down the line 170 m to its side, with a predicted error under a metre at 0.1 dB)."""
    err = np.asarray(predicted_error_m, dtype=np.float64)  # None -> NaN
    ok = np.isfinite(err) & (err < params.trigger_error_m)
    if estimate_enu_m is not None and area is not None:
        est = np.asarray(estimate_enu_m, dtype=float)
        placed = area.contains(est)
        if outside is not None:
            placed = placed | np.asarray(outside, dtype=bool)
        ok = ok & np.all(np.isfinite(est[..., :2]), axis=-1) & placed
    if misfit is not None and readings is not None:
        ok = ok & explains_readings(misfit, readings)
    if off_line is not None:
        ok = ok & np.asarray(off_line, dtype=bool)
    return np.asarray(ok)


def plan_pattern(estimate_enu_m: npt.ArrayLike, covariance_m2: npt.ArrayLike,
                 start_enu_m: npt.ArrayLike, altitude_up_m: float, area: AreaBox | None,
                 params: ActiveSearch, home_enu_m: npt.ArrayLike | None = None,
                 geofence_m: float | None = None) -> Pattern:
    """Two legs through the estimate along the principal axes of its covariance.

    Parameters
    ----------
    estimate_enu_m : (..., 3) the primary estimate, metres ENU (up = the target altitude).
    covariance_m2 : (..., 2, 2) its horizontal (east, north) covariance, m^2; NaN or singular
        means unknown: both half-legs ``max_half_leg_m``, along east and north.
    start_enu_m : (..., 3) where the vehicle is (the trigger measurement's position).
    altitude_up_m : the flight altitude (ENU up, metres): the up column of every waypoint.
    area : the survey rectangle; every waypoint is moved to its nearest point inside. None for
        an estimate found outside the survey: only the geofence then bounds the pattern.
    home_enu_m, geofence_m : with both, every waypoint is also kept within ``geofence_m``
        (horizontal metres) of home: moved to the nearest point of area and disc (of the disc
        alone without an area).

    Half-leg along axis i: min(max(floor, uncertainty_sigmas * sqrt(lambda_i)), max_half_leg_m)
    with lambda_i the covariance's eigenvalue. ``leg_points`` points evenly from -half to +half.
    The first leg flown is the one whose nearer (constrained) end is closer to the start, from
    that end; the second starts from its end nearer to where the first finished.
    """
    est = np.asarray(estimate_enu_m, dtype=float)
    cov = np.asarray(covariance_m2, dtype=float)
    start = np.asarray(start_enu_m, dtype=float)
    batch = np.broadcast_shapes(est.shape[:-1], cov.shape[:-2], start.shape[:-1])
    est = np.broadcast_to(est, (*batch, 3))
    cov = np.broadcast_to(cov, (*batch, 2, 2))
    start = np.broadcast_to(start, (*batch, 3))

    axes, sigmas, usable = _principal_axes(cov)  # (..., 2, 2) rows major, minor; (..., 2)
    if params.min_half_leg_m is None:
        floor = np.maximum(altitude_up_m - est[..., 2], 0.0)
    else:
        floor = np.full(batch, params.min_half_leg_m)
    half = np.minimum(np.maximum(floor[..., None], params.uncertainty_sigmas * sigmas),
                      params.max_half_leg_m)
    half = np.where(usable[..., None], half, params.max_half_leg_m)

    t = np.linspace(-1.0, 1.0, params.leg_points)  # (P,)
    legs = (est[..., None, None, :2]
            + (half[..., :, None, None] * t[:, None]) * axes[..., :, None, :])  # (..., 2, P, 2)
    home = None if home_enu_m is None else np.asarray(home_enu_m, dtype=float)[..., None, None, :2]
    legs = _constrain(legs, area, home, geofence_m)

    # the first leg: the one with the nearer end to the start, flown from that end
    here = start[..., None, :2]
    d_first = np.linalg.norm(legs[..., :, 0, :] - here, axis=-1)  # (..., 2)
    d_last = np.linalg.norm(legs[..., :, -1, :] - here, axis=-1)
    near = np.minimum(d_first, d_last)
    swap = near[..., 1] < near[..., 0]  # the minor leg first
    leg_a = np.where(swap[..., None, None], legs[..., 1, :, :], legs[..., 0, :, :])
    leg_b = np.where(swap[..., None, None], legs[..., 0, :, :], legs[..., 1, :, :])
    rev_a = np.where(swap, d_last[..., 1] < d_first[..., 1], d_last[..., 0] < d_first[..., 0])
    leg_a = np.where(rev_a[..., None, None], leg_a[..., ::-1, :], leg_a)
    finish = leg_a[..., -1:, :]
    rev_b = (np.linalg.norm(leg_b[..., -1, :] - finish[..., 0, :], axis=-1)
             < np.linalg.norm(leg_b[..., 0, :] - finish[..., 0, :], axis=-1))
    leg_b = np.where(rev_b[..., None, None], leg_b[..., ::-1, :], leg_b)

    horizontal = np.concatenate([leg_a, leg_b], axis=-2)  # (..., K, 2)
    waypoints = np.concatenate(
        [horizontal, np.full((*horizontal.shape[:-1], 1), float(altitude_up_m))], axis=-1)
    order = np.stack([swap, ~swap], axis=-1).astype(int)  # leg index of each flown leg

    valid = np.all(np.isfinite(est), axis=-1)
    nan = ~valid
    return Pattern(
        waypoints_enu_m=np.where(nan[..., None, None], np.nan, waypoints),
        centre_enu_m=np.where(nan[..., None], np.nan, est),
        axes_enu=np.where(nan[..., None, None], np.nan,
                          np.take_along_axis(axes, order[..., :, None], axis=-2)),
        half_legs_m=np.where(nan[..., None], np.nan, np.take_along_axis(half, order, axis=-1)),
        sigmas_m=np.where(nan[..., None], np.nan, np.take_along_axis(sigmas, order, axis=-1)),
    )


def left_pattern(estimate_enu_m: npt.ArrayLike, pattern: Pattern, area: AreaBox | None,
                 params: ActiveSearch) -> BoolArray:
    """True (...) where the estimate has left the pattern: horizontally farther than
    ``fallback_factor`` times the longer half-leg from the pattern's centre, or outside the
    area (not checked with ``area`` None: a pattern planned outside the survey). A NaN
    estimate (no fix yet) or a NaN pattern has not left."""
    est = np.asarray(estimate_enu_m, dtype=float)
    centre = pattern.centre_enu_m
    finite = (np.all(np.isfinite(est[..., :2]), axis=-1)
              & np.all(np.isfinite(centre[..., :2]), axis=-1))
    reach = params.fallback_factor * np.max(pattern.half_legs_m, axis=-1)
    with np.errstate(invalid="ignore"):
        far = np.linalg.norm(est[..., :2] - centre[..., :2], axis=-1) > reach
    if area is None:
        return np.asarray(finite & far)
    outside = ~area.contains(np.where(finite[..., None], est[..., :2], 0.0))
    return np.asarray(finite & (far | outside))


def _principal_axes(cov: FloatArray) -> tuple[FloatArray, FloatArray, BoolArray]:
    """Unit axes (..., 2, 2) (row 0 the major axis, row 1 the minor, east component >= 0),
    their standard deviations (..., 2) and whether the covariance is usable (finite, positive
    definite); unusable ones get east, north and NaN deviations."""
    finite = np.all(np.isfinite(cov), axis=(-2, -1))
    safe = np.where(finite[..., None, None], 0.5 * (cov + np.swapaxes(cov, -1, -2)), _EAST_NORTH)
    lam, vec = np.linalg.eigh(safe)  # ascending eigenvalues, eigenvectors in columns
    usable = finite & (lam[..., 0] > 0)
    axes = np.swapaxes(vec, -1, -2)[..., ::-1, :]  # rows, major first
    # a deterministic sign: east component positive (north positive when east is zero)
    flip = (axes[..., 0] < 0) | ((axes[..., 0] == 0) & (axes[..., 1] < 0))
    axes = np.where(flip[..., None], -axes, axes)
    axes = np.where(usable[..., None, None], axes, _EAST_NORTH)
    sigmas = np.where(usable[..., None], np.sqrt(np.maximum(lam[..., ::-1], 0.0)), np.nan)
    return axes, sigmas, usable


def _constrain(points: FloatArray, area: AreaBox | None, home: FloatArray | None,
               geofence_m: float | None) -> FloatArray:
    """(east, north) points (..., 2) moved to the nearest point inside the area, and, with a
    home (broadcastable (..., 2)) and geofence radius, of the area within that radius (of the
    disc alone without an area)."""
    if area is None:
        return _into_disc(points, home, geofence_m)
    inside = area.clip(points)
    if home is None or geofence_m is None:
        return inside
    home = np.broadcast_to(home, inside.shape)
    ok = np.linalg.norm(inside - home, axis=-1) <= geofence_m
    if bool(np.all(ok | ~np.isfinite(inside[..., 0]))):
        return inside
    nearest = _nearest_in_area_and_disc(points, area, home, geofence_m)
    return np.where(ok[..., None], inside, nearest)


def _into_disc(points: FloatArray, home: FloatArray | None,
               geofence_m: float | None) -> FloatArray:
    """(east, north) points (..., 2) moved radially onto the disc of ``geofence_m`` about
    ``home`` where they lie beyond it (unchanged without a home and radius)."""
    if home is None or geofence_m is None:
        return points
    offset = points - home
    reach = np.linalg.norm(offset, axis=-1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        scale = np.where(reach > geofence_m, geofence_m / reach, 1.0)
    return np.asarray(home + offset * scale)


def _nearest_in_area_and_disc(points: FloatArray, area: AreaBox, centre: FloatArray,
                              radius_m: float) -> FloatArray:
    """The nearest point (..., 2) of (rectangle intersected with disc) to each point.

    The boundary of the intersection is made of rectangle edges cut to the disc (chords) and
    arcs of the circle inside the rectangle; the nearest point on an arc is the radial
    projection or an arc end (a chord end), so the candidates are the radial projection (if
    inside the rectangle) and the projection onto each chord. Where the disc misses the
    rectangle there is no candidate and the point stays on the rectangle (the lawnmower would
    have failed the geofence check before the flight).
    """
    uv = area.to_local(points)
    h = area.to_local(centre)
    w, ht = area.width_m, area.height_m
    candidates, valid = [], []
    offset = uv - h
    dist = np.linalg.norm(offset, axis=-1, keepdims=True)
    radial = h + offset * (radius_m / np.where(dist > 0, dist, 1.0))
    tol = 1e-9 * max(w, ht)
    candidates.append(radial)
    valid.append((radial[..., 0] >= -tol) & (radial[..., 0] <= w + tol)
                 & (radial[..., 1] >= -tol) & (radial[..., 1] <= ht + tol))
    corners = np.array([[0.0, 0.0], [w, 0.0], [w, ht], [0.0, ht]])
    for k in range(4):
        a, d = corners[k], corners[(k + 1) % 4] - corners[k]
        length2 = float(d @ d)
        f = a - h
        b = f @ d
        c = np.einsum("...i,...i->...", f, f) - radius_m**2
        disc = b * b - length2 * c
        root = np.sqrt(np.maximum(disc, 0.0))
        lo = np.maximum((-b - root) / length2, 0.0)
        hi = np.minimum((-b + root) / length2, 1.0)
        t = np.clip(((uv - a) @ d) / length2, lo, np.maximum(lo, hi))
        candidates.append(a + t[..., None] * d)
        valid.append((disc >= 0) & (lo <= hi))
    cand = np.stack(candidates, axis=-2)  # (..., 5, 2)
    ok = np.stack(valid, axis=-1)  # (..., 5)
    gap = np.where(ok, np.linalg.norm(cand - uv[..., None, :], axis=-1), np.inf)
    best = np.take_along_axis(cand, np.argmin(gap, axis=-1)[..., None, None], axis=-2)[..., 0, :]
    any_ok = np.any(ok, axis=-1)
    clipped = np.stack([np.clip(uv[..., 0], 0.0, w), np.clip(uv[..., 1], 0.0, ht)], axis=-1)
    return area.from_local(np.where(any_ok[..., None], best, clipped))
