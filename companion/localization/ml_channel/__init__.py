"""Robust maximum likelihood with the channel unknown (ML-CH): position, PL0 and the exponent.

Model. A range measured with the assumed eq. (1) (exponent alpha, PL0) from a channel whose
true exponent is n and true PL0 another is, in the log domain,

    ln rho_i = a + b ln d_i(x) + e_i,   b = n / alpha,   a = (PL0_true - PL0) ln 10 / (10 alpha)

(d0 = 1 m), e_i the shadowing in ln units (sigma_dB ln 10 / (10 alpha)). The unknowns are the
target's east and north (its altitude known, as for ML) and (a, b). (a, b) enter linearly: at
each position they are the regression of ln rho on [1, ln d] and are eliminated in closed form
(variable projection), so the solver steps in (east, north) only, with the reduced (Schur
complement) Hessian. Reported: the exponent b alpha, the PL0 correction 10 alpha a / ln 10 dB
and the robust scale in dB (:class:`ChannelFit`).

Identifiability (no fix where it fails):

* at least ``MIN_ANCHORS`` (6) usable readings: four unknowns and a scale with some
  redundancy (``NoFix.TOO_FEW_ANCHORS``);
* the anchors not on one line (the estimator checks their spread against
  ``min_anchor_spread_m``): along a line, range scale, exponent and cross-track distance trade
  off (``NoFix.COLLINEAR``), as does a reduced information without two independent directions
  at the solution;
* the anchors' distances to the estimate spanning a range: the RMS spread of ln d at least
  ``MIN_LOG_SPREAD`` (otherwise a and b are one unknown), and ``MIN_EXPONENT_RATIO`` < b <
  ``MAX_EXPONENT_RATIO`` (the signal must fall with distance; a b beyond the largest exponent
  a mission may state is a fit run away) (``NoFix.CHANNEL_UNIDENTIFIED``).

Robust loss. Huber's rho in the (ln, equivalently dB) residual, threshold ``HUBER_K`` robust
standard deviations, with the scale 1.4826 x the median absolute residual re-estimated at every
pass of iteratively reweighted least squares until position and scale settle; the result is the
Huber M-estimate at its own MAD scale. A 30 dB drop then pulls with a bounded weight.

Predicted error. The sandwich covariance A^-1 B A^-1 of the M-estimate (Huber 1967), with
A = sum psi'(u_i) J_i J_i^T and B = s^2 kappa sum_ij R_ij J_i J_j^T, J_i = d r_i / d(x, y, a, b),
kappa the mean squared psi-score (n - 4 degrees of freedom) and R_ij = exp(-|p_i - p_j| / dc)
Gudmundson's correlation of the shadowing between anchors p_i and p_j (``decorrelation_m``
given, or estimated from the residual scores' correlogram over pairwise distance, the fit's
absorption of the shadowing accounted for:
``ml_channel.correlogram.correlogram_decorrelation_m``). It
covers the error under mismatch (the exponent is fitted), outliers (psi bounded) and
correlation, where the i.i.d. CRLB at the assumed exponent does not. Where the cost is not
quadratic over the sandwich's 95 % ellipse (early in a flight: the estimate pulled towards the
anchors flown, the cost far flatter beyond them), the covariance is grown along rays to the
region the profile likelihood gives (:mod:`~companion.localization.ml_channel.region`; the
sandwich's own where the cost is quadratic). The fit is O(anchors) per pass; the covariance
O(anchors^2) pairs (compiled), computed only where asked; its growth O(anchors) per ray step.

Outside the survey. With an ``area`` the fit is constrained to it (projected steps, as ML). A
constrained estimate on the area's edge is fitted again without the area; when that estimate
lies outside and is clearly likelier, the fit is reported outside with the unconstrained
estimate and its compass bearing from the survey's centre. "Clearly likelier": the Huber
likelihood ratio LR = 2 (L_constrained - L_unconstrained) at the unconstrained fit's scale,
divided by the mean eigenvalue of C V (C the reduced Huber curvature of the position, V the
sandwich covariance, floored at 1: correlated readings inflate LR by about that factor,
Rotnitzky & Jewell 1990), exceeds ``OUTSIDE_THRESHOLD`` = 5.41. For an emitter on an edge
(inside) the ratio follows 1/2 chi^2_0 + 1/2 chi^2_1 (a parameter on the boundary of its
space, Self & Liang 1987), so 1 % of such fits are called outside (more at a corner).

The package: this module states the problem and its fit (:class:`ChannelProblem`,
:func:`fit_channel`, :class:`ChannelFit`); :mod:`.kernel` is the compiled fit,
:mod:`.sandwich` its covariance under correlated shadowing, :mod:`.correlogram` the
decorrelation distance estimated from the residuals, :mod:`.region` the 95 % region grown where
the cost is not quadratic.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from companion.localization.anchor_arrays import AnchorArrays, kernel_array
from companion.localization.area import COMPASS_POINTS, AreaBox
from companion.localization.fix import NoFix
from companion.localization.ml_channel import kernel
from companion.localization.ml_channel.region import grow_rows
from companion.localization.ml_channel.sandwich import sandwich_rows

FloatArray = npt.NDArray[np.float64]

MIN_ANCHORS = 6
"""Usable readings needed: (east, north, a, b) and a robust scale with some redundancy."""
MIN_LOG_SPREAD = 0.05
"""RMS spread of ln d_i (ln units: distances alike within about 5 %) below which a and b are
not told apart."""
MIN_EXPONENT_RATIO = 0.1
"""b = n / alpha at or below this is no fix: the signal does not fall with distance."""
MAX_EXPONENT_RATIO = 5.0
"""b at or above this is no fix (an exponent of 10 at alpha = 2: the fit has run away)."""
MAX_CACHED_PAIRS = 20_000_000
"""Anchor pairs whose correlation a one-row problem keeps (160 MB: about 6,300 anchors, a
two-hour log in 10 m bins); beyond, each sandwich computes them afresh."""
OUTSIDE_THRESHOLD = 5.41
"""The adjusted likelihood ratio above which an edge estimate is reported outside: for an
emitter on an edge the ratio follows 1/2 chi^2_0 + 1/2 chi^2_1 (Self & Liang 1987), which
exceeds 5.41 with probability 1 %."""
EDGE_TOLERANCE_M = 1e-3
"""A constrained estimate within this of the area's boundary sits on it (metres)."""


@dataclass(frozen=True)
class ChannelFit:
    """A batch (...) of ML-CH fits. ``position_enu_m`` (..., 3) is the reported estimate (the
    unconstrained one where ``outside``), NaN where ``no_fix`` != 0; ``log_offset`` a and
    ``exponent_ratio`` b of ln rho = a + b ln d; ``scale_ln`` the robust scale of the ln
    residuals; ``cost`` the Huber cost at it; ``covariance_m2`` (..., 2, 2) the sandwich
    covariance of (east, north), metres^2, grown to the profile likelihood's 95 % region (NaN
    where not computed), ``sandwich_covariance_m2`` the same before it was grown (the two
    alike when ``solve`` grew none); ``decorrelation_m`` the dc it used.
    ``outside`` (...) marks an emitter found outside the area, ``unconstrained_enu_m`` (..., 3)
    the fit without the area where it was tried (NaN elsewhere), ``outside_statistic`` its
    adjusted likelihood ratio and ``bearing_deg`` the compass bearing (0 = north, 90 = east)
    of ``unconstrained_enu_m`` from the area's centre."""

    position_enu_m: FloatArray
    no_fix: npt.NDArray[np.int64]
    log_offset: FloatArray
    exponent_ratio: FloatArray
    scale_ln: FloatArray
    cost: FloatArray
    covariance_m2: FloatArray
    sandwich_covariance_m2: FloatArray
    decorrelation_m: FloatArray
    outside: npt.NDArray[np.bool_]
    unconstrained_enu_m: FloatArray
    outside_statistic: FloatArray
    bearing_deg: FloatArray

    @property
    def ok(self) -> npt.NDArray[np.bool_]:
        """True where the fit is a fix."""
        return self.no_fix == NoFix.FIX

    def exponent(self, assumed_exponent: float) -> FloatArray:
        """The fitted path-loss exponent n = b alpha (...)."""
        return np.asarray(self.exponent_ratio * assumed_exponent)

    def pl0_correction_db(self, assumed_exponent: float) -> FloatArray:
        """dB to add to the assumed PL0 (at d0 = 1 m) to match the fit (...)."""
        return np.asarray(10.0 * assumed_exponent * self.log_offset / math.log(10.0))

    def sigma_db(self, assumed_exponent: float) -> FloatArray:
        """The robust scale of the readings about the fitted model, dB (...)."""
        return np.asarray(10.0 * assumed_exponent * self.scale_ln / math.log(10.0))

    def direction(self) -> npt.NDArray[np.str_]:
        """The compass point (N, NE, ..., NW) of ``bearing_deg`` where ``outside``, else ""."""
        point = np.asarray(COMPASS_POINTS)[
            (np.round(np.nan_to_num(self.bearing_deg) / 45.0).astype(int)) % 8]
        return np.where(self.outside, point, "")

    def predicted_error_m(self) -> FloatArray:
        """sqrt(trace(covariance)) (...), metres: the RMS error the fit predicts for itself."""
        return np.asarray(np.sqrt(np.abs(np.trace(self.covariance_m2, axis1=-2, axis2=-1))))


class ChannelProblem(AnchorArrays):
    """A batch of ML-CH problems as the compiled solver takes them (:class:`~companion.
    localization.anchor_arrays.AnchorArrays`). A one-row problem keeps the shadowing's
    correlation between its anchors from one sandwich to the next while dc stands
    (:func:`~companion.localization.ml_channel.sandwich.sandwich_rows`' ``rho_cache``)."""

    def __init__(self, anchors: FloatArray, log_range: FloatArray, weight: FloatArray,
                 z_t: FloatArray, batch: tuple[int, ...], count: int) -> None:
        super().__init__(anchors, log_range, weight, z_t, batch, count)
        self._rho = np.empty(0)
        self._rho_state = np.array([np.nan, 0.0])

    def _pair_cache(self) -> tuple[FloatArray, FloatArray]:
        """The correlation cache and its state, grown (doubling) to hold every pair; empty
        (no cache) for a batch or beyond ``MAX_CACHED_PAIRS``."""
        pairs = self.count * (self.count - 1) // 2
        if len(self.z_t) != 1 or pairs > MAX_CACHED_PAIRS:
            return np.empty(0), self._rho_state
        if len(self._rho) < max(pairs, 1):
            grown = np.empty(min(max(2 * pairs, 1024), MAX_CACHED_PAIRS))
            grown[:len(self._rho)] = self._rho
            self._rho = grown
        return self._rho, self._rho_state

    def solve(self, starts_enu_m: Sequence[FloatArray], *, area: AreaBox | None = None,
              scale_starts_ln: FloatArray | None = None, covariance: bool = True,
              decorrelation_m: float | None = None,
              only: npt.NDArray[np.bool_] | None = None, region: bool = True) -> ChannelFit:
        """Fits from the likeliest of ``starts_enu_m`` (each (..., 3); NaN = no start) and the
        anchor of the smallest measured range.

        ``scale_starts_ln`` (batch; NaN = none) weights the first pass (a previous fit's
        scale); ``covariance`` computes the sandwich covariance (O(anchors^2) a row);
        ``decorrelation_m`` is Gudmundson's dc (metres; 0 = independent readings, None =
        estimated from the residuals); ``only`` (batch; None = all) fits only the rows where
        it is True, the others left unfitted (no fix, ``NoFix.TOO_FEW_ANCHORS``, NaN);
        ``region`` grows each covariance to the profile likelihood's 95 % region
        (:mod:`~companion.localization.ml_channel.region`; False: the sandwich alone, and
        the growth's cost saved); the fit keeps the sandwich before growth either way."""
        rows = len(self.z_t)
        starts = np.stack([*(np.broadcast_to(s[..., :2], (*self.batch, 2)).reshape(-1, 2)
                             for s in starts_enu_m), self._strongest()])
        if area is not None:
            starts = area.clip(starts)
        has_start = np.isfinite(starts).all(axis=2).any(axis=0)
        skip = (self._usable < MIN_ANCHORS) | ~has_start
        if only is not None:
            skip |= ~np.broadcast_to(only, self.batch).reshape(-1)
        no_fix = np.where(skip, NoFix.TOO_FEW_ANCHORS, NoFix.FIX).astype(np.int64)
        scale0 = (np.full(rows, np.nan) if scale_starts_ln is None else kernel_array(
            np.broadcast_to(scale_starts_ln, self.batch).reshape(-1)))
        box = _box(area)
        out = self._fit(starts, scale0, no_fix == NoFix.FIX, box)
        no_fix = np.where(no_fix == NoFix.FIX, _identified(out), no_fix)
        ok = no_fix == NoFix.FIX
        cov = np.full((rows, 2, 2), np.nan)
        dc = np.full(rows, np.nan)
        outside = np.zeros(rows, dtype=bool)
        free = np.full((rows, 3), np.nan)
        statistic = np.full(rows, np.nan)
        bearing = np.full(rows, np.nan)
        if area is not None:
            uv = area.to_local(out[:, kernel.FIT_POSITION])
            on_edge = ok & ((uv[:, 0] <= EDGE_TOLERANCE_M) | (uv[:, 1] <= EDGE_TOLERANCE_M)
                            | (uv[:, 0] >= area.width_m - EDGE_TOLERANCE_M)
                            | (uv[:, 1] >= area.height_m - EDGE_TOLERANCE_M))
            if on_edge.any():
                out, cov, dc, outside, free, statistic = self._outside(
                    area, starts, out, on_edge, decorrelation_m)
                centre = area.from_local(np.array([area.width_m / 2, area.height_m / 2]))
                offset = free[:, kernel.FIT_POSITION] - centre
                bearing = np.where(np.isfinite(free[:, kernel.FIT_EAST]),
                                   np.degrees(np.arctan2(offset[:, 0], offset[:, 1])) % 360.0,
                                   np.nan)
        if covariance:
            todo = ok & ~np.isfinite(cov[:, 0, 0])
            if todo.any():
                full, _, used = self.sandwich(out, todo, decorrelation_m)
                cov = np.where(todo[:, None, None], full[:, :2, :2], cov)
                dc = np.where(todo, used, dc)
        grown = self.grown(out, cov, ~outside, area) if region else cov
        position = np.column_stack([np.where(ok[:, None], out[:, kernel.FIT_POSITION], np.nan),
                                    np.where(ok, self.z_t, np.nan)])
        b = self.batch

        def shaped(values: FloatArray) -> FloatArray:
            return values.reshape((*b, *values.shape[1:]))

        return ChannelFit(
            position_enu_m=shaped(position), no_fix=no_fix.reshape(b),
            log_offset=shaped(out[:, kernel.FIT_LOG_OFFSET]),
            exponent_ratio=shaped(out[:, kernel.FIT_EXPONENT_RATIO]),
            scale_ln=shaped(out[:, kernel.FIT_SCALE]), cost=shaped(out[:, kernel.FIT_COST]),
            covariance_m2=shaped(grown), sandwich_covariance_m2=shaped(cov),
            decorrelation_m=shaped(dc), outside=outside.reshape(b),
            unconstrained_enu_m=shaped(free), outside_statistic=shaped(statistic),
            bearing_deg=shaped(bearing))

    def _strongest(self) -> FloatArray:
        """(east, north) (B, 2) of each row's anchor with the smallest measured range (NaN
        without one): near the emitter whatever the channel, so a start that keeps the fit out
        of the mirror basin of b < 0 (the far corner, the signal rising with distance)."""
        rows = len(self.z_t)
        if self.count == 0:
            return np.full((rows, 2), np.nan)
        used = self._weight[:, :self.count] > 0
        index = np.argmin(np.where(used, self._log_range[:, :self.count], np.inf), axis=1)
        anchors = self._anchors[:, :self.count, :2]
        xy = (anchors[0, index] if len(anchors) == 1
              else np.take_along_axis(anchors, index[:, None, None], axis=1)[:, 0])
        return np.where(np.asarray(used.any(axis=1))[:, None], xy, np.nan)

    def sandwich(self, fit: FloatArray, active: npt.NDArray[np.bool_],
                 decorrelation_m: float | None) -> tuple[FloatArray, FloatArray, FloatArray]:
        """The sandwich covariance (B, 4, 4) of (x, y, a, b) at the kernel's ``fit`` rows
        (B, >= 5), the reduced Huber curvature of the position (B, 2, 2) and the dc used."""
        rows = len(self.z_t)
        cov = np.full((rows, 4, 4), np.nan)
        info = np.full((rows, 2, 2), np.nan)
        used = np.full(rows, np.nan)
        dc = np.full(rows, np.nan if decorrelation_m is None else float(decorrelation_m))
        sandwich_rows(self._anchors, self._spans, self._log_range, self._weight, self.z_t,
                      self.count, kernel_array(fit), dc, _flags(active), cov, info, used,
                      *self._pair_cache())
        return cov, info, used

    def grown(self, fit: FloatArray, cov: FloatArray, bounded: npt.NDArray[np.bool_],
              area: AreaBox | None) -> FloatArray:
        """The covariances ``cov`` (B, 2, 2), metres^2, grown to the profile likelihood's
        95 % region at the kernel's ``fit`` rows (B, >= 5: x, y, a, b, scale;
        :mod:`~companion.localization.ml_channel.region`), the rays of the rows ``bounded``
        (B,) stopping at the ``area``; NaN rows stay NaN; ``cov`` itself is left as it was."""
        grown = kernel_array(np.array(cov, dtype=float))
        grow_rows(self._anchors, self._log_range, self._weight, self.z_t, self.count,
                  kernel_array(fit), _flags(np.isfinite(cov).all(axis=(1, 2))), _flags(bounded),
                  _box(area), grown)
        return grown

    def _fit(self, starts: FloatArray, scale0: FloatArray, active: npt.NDArray[np.bool_],
             box: FloatArray) -> FloatArray:
        """The kernel's fit (B, ``kernel.FIT_COLUMNS``) of the ``active`` rows (NaN elsewhere)."""
        out = np.full((len(self.z_t), kernel.FIT_COLUMNS), np.nan)
        kernel.solve_rows(self._anchors, self._log_range, self._weight, self.z_t, self.count,
                          kernel_array(starts), scale0, _flags(active), box, out)
        return out

    def _outside(self, area: AreaBox, starts: FloatArray, out: FloatArray,
                 on_edge: npt.NDArray[np.bool_], decorrelation_m: float | None
                 ) -> tuple[FloatArray, FloatArray, FloatArray, npt.NDArray[np.bool_],
                            FloatArray, FloatArray]:
        """The outside test of the rows ``on_edge`` (see the module docstring): the fit rows
        with the unconstrained fit where it wins, their covariance (B, 2, 2) and dc, the flag,
        the unconstrained estimate (B, 3) and the adjusted likelihood ratio."""
        rows = len(self.z_t)
        edge_starts = np.concatenate([out[None, :, :2], starts])
        free = self._fit(kernel_array(edge_starts), kernel_array(out[:, kernel.FIT_SCALE]),
                         on_edge, np.empty(0))
        valid = (on_edge & (_identified(free) == NoFix.FIX)
                 & ~area.contains(free[:, kernel.FIT_POSITION], 0.0))
        constrained_cost = np.full(rows, np.nan)
        kernel.profile_costs(self._anchors, self._log_range, self._weight, self.z_t, self.count,
                             kernel_array(out[:, kernel.FIT_POSITION]),
                             kernel_array(free[:, kernel.FIT_SCALE]),
                             _flags(valid), constrained_cost)
        ratio = 2.0 * (constrained_cost - free[:, kernel.FIT_COST])
        cov4, info, used = self.sandwich(free, valid, decorrelation_m)
        cov = cov4[:, :2, :2]
        inflation = np.maximum(np.trace(info @ np.nan_to_num(cov), axis1=1, axis2=2) / 2.0, 1.0)
        statistic = np.where(valid, ratio / inflation, np.nan)
        outside = valid & (statistic > OUTSIDE_THRESHOLD)
        unconstrained = np.column_stack([free[:, kernel.FIT_POSITION], self.z_t])
        unconstrained[~valid] = np.nan
        fit = np.where(outside[:, None], free, out)
        return (fit, np.where(outside[:, None, None], cov, np.nan), np.where(outside, used,
                np.nan), outside, unconstrained, statistic)


def fit_channel(anchors_enu_m: FloatArray, ranges_m: FloatArray,
                starts_enu_m: Sequence[FloatArray], target_up_m: npt.ArrayLike, *,
                area: AreaBox | None = None, weights: FloatArray | None = None,
                covariance: bool = True, decorrelation_m: float | None = None,
                spans_m: FloatArray | None = None, region: bool = True) -> ChannelFit:
    """ML-CH fits of anchors (S, 3) or (..., S, 3) with ranges (..., S) (NaN = missing) from
    the likeliest of ``starts_enu_m``, the anchors averaging ``spans_m`` (S,) or (..., S)
    metres of travel each (bins; None = point readings); see :meth:`ChannelProblem.solve`."""
    problem = ChannelProblem.of(anchors_enu_m, ranges_m, target_up_m, weights, spans_m)
    return problem.solve(starts_enu_m, area=area, covariance=covariance,
                         decorrelation_m=decorrelation_m, region=region)


def warm_up() -> None:
    """Compile (on a cold numba cache) or load the kernels, so that a flight does not pay it
    at its first ML-CH estimate."""
    grid = np.array([[e, n, 10.0] for e in (0.0, 25.0, 50.0) for n in (0.0, 25.0, 50.0)])
    ranges = np.linalg.norm(grid - np.array([70.0, 30.0, 0.0]), axis=1) ** 1.5
    fit_channel(grid, ranges, (np.array([25.0, 25.0, 0.0]),), 0.0,
                area=AreaBox((0.0, 0.0), (1.0, 0.0), 50.0, 50.0), decorrelation_m=None)


def _identified(out: FloatArray) -> npt.NDArray[np.int64]:
    """NoFix of each kernel fit row (B, ``kernel.FIT_COLUMNS``): singular reduced information,
    or a channel not told apart from the range (flat ln d, b too small); NaN rows (not fitted)
    FIX."""
    ratio = out[:, kernel.FIT_EXPONENT_RATIO]
    flat = ((out[:, kernel.FIT_LOG_SPREAD] < MIN_LOG_SPREAD) | (ratio <= MIN_EXPONENT_RATIO)
            | (ratio >= MAX_EXPONENT_RATIO))
    reason = np.where(out[:, kernel.FIT_SINGULAR] > 0, NoFix.COLLINEAR,
                      np.where(flat, NoFix.CHANNEL_UNIDENTIFIED, NoFix.FIX))
    return reason.astype(np.int64)


def _flags(values: npt.ArrayLike) -> npt.NDArray[np.bool_]:
    """Booleans as the kernels take them: C-contiguous and writable (one specialisation)."""
    return np.require(values, dtype=bool, requirements=["C", "W"])


def _box(area: AreaBox | None) -> FloatArray:
    """The area as the kernels take it (corner, along, width, height), or empty."""
    if area is None:
        return np.empty(0)
    return np.array([*area.corner_enu_m, *area.along, area.width_m, area.height_m])
