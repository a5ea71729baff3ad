"""Maximum-likelihood refinement on the dB-domain model of eq. (1), batched.

Under log-normal shadowing the RSSI in dB is Gaussian about P0 - 10 alpha log10(d_i), and a
measured distance is eq. (1) inverted, so ln(rho_i) = ln(d_i) - n_i ln 10 / (10 alpha). The
log-likelihood of a target position is therefore, up to constants and the factor
(10 alpha / (sigma ln 10))^2 / 2,

    -sum_i (ln d_i(x) - ln rho_i - c)^2

with c = 0 when the transmit power is known. With it unknown (the ``unknown_pl0`` variant) the
offset c is estimated jointly; being linear it is eliminated in closed form (the weighted mean
residual; variable projection), so each step is still a 2 x 2 solve. c is the log of the
factor by which every measured distance is too short: PL0 assumed too large by
10 alpha c / ln 10 dB (:func:`pl0_correction_db`).

The target altitude is known (as in the flat-trajectory LLS), so the unknowns are east and
north. The solver is Levenberg-Marquardt (Marquardt's diagonal scaling) over a flattened batch,
each row iterated to its own convergence in compiled code (:mod:`~companion.localization.
ml_kernel`). With an ``area``, every step is clipped into it (a projected step), so the
estimate never leaves the survey area. ``scipy.optimize.least_squares`` solves the same problem
one estimate at a time (the tests use it as the reference); the Monte Carlo needs millions of
estimates, hence this batched solver.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from companion.localization import ml_kernel
from companion.localization.anchor_arrays import AnchorArrays, kernel_array
from companion.localization.area import AreaBox
from companion.localization.fix import NoFix

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class MlFit:
    """Batch of ML estimates: ``position_enu_m`` (..., 3) NaN where ``no_fix`` (...) != 0;
    ``log_bias`` (...) the fitted c (0 when PL0 is known); ``cost`` (...) the final sum of
    squared log residuals."""

    position_enu_m: FloatArray
    no_fix: npt.NDArray[np.int64]
    log_bias: FloatArray
    cost: FloatArray

    @property
    def ok(self) -> npt.NDArray[np.bool_]:
        """True where the estimate is a fix."""
        return self.no_fix == NoFix.FIX


class MlProblem(AnchorArrays):
    """A batch of ML problems as the compiled solver takes them (:class:`~companion.
    localization.anchor_arrays.AnchorArrays`). Grown one anchor at a time with PL0 known, the
    local model at the previous estimate is the one kept from the last solve plus the new
    anchor's share."""

    def __init__(self, anchors: FloatArray, log_range: FloatArray, weight: FloatArray,
                 z_t: FloatArray, batch: tuple[int, ...], count: int) -> None:
        super().__init__(anchors, log_range, weight, z_t, batch, count)
        # each row's last local model and position, and how many anchors it holds (-1: none)
        self._cache = np.zeros((len(z_t), 12))
        self._cache_count = np.full(len(z_t), -1, dtype=np.int64)

    def _appended(self) -> None:
        ml_kernel.extend_cache(self._anchors, self._log_range, self._weight, self.z_t,
                               self.count, self._cache, self._cache_count)

    def solve(self, starts_enu_m: Sequence[FloatArray], *, area: AreaBox | None = None,
              unknown_pl0: bool = False) -> MlFit:
        """ML estimates from the likeliest of ``starts_enu_m`` (each (..., 3); NaN = no start).

        Fewer usable anchors than unknowns + 1 (3, or 4 with PL0 unknown), or no start, give
        ``TOO_FEW_ANCHORS``; an information matrix without two independent directions at the
        solution gives ``COLLINEAR``."""
        starts = np.stack([np.broadcast_to(s[..., :2], (*self.batch, 2)).reshape(-1, 2)
                           for s in starts_enu_m])
        if area is not None:
            starts = area.clip(starts)
        has_start = np.isfinite(starts).all(axis=2).any(axis=0)
        no_fix = np.where((self._usable < 3 + unknown_pl0) | ~has_start,
                          NoFix.TOO_FEW_ANCHORS, NoFix.FIX)
        rows = len(no_fix)
        xy, cost, bias = np.full((rows, 2), np.nan), np.full(rows, np.nan), np.zeros(rows)
        singular = np.zeros(rows, dtype=bool)
        box = np.empty(0) if area is None else np.array([*area.corner_enu_m, *area.along,
                                                         area.width_m, area.height_m])
        ml_kernel.solve_rows(self._anchors, self._log_range, self._weight, self.z_t,
                             self.count, kernel_array(starts), no_fix == NoFix.FIX,
                             unknown_pl0, box, xy, cost, bias, singular, self._cache,
                             self._cache_count)
        no_fix[singular] = NoFix.COLLINEAR
        ok = no_fix == NoFix.FIX
        position = np.column_stack([np.where(ok[:, None], xy, np.nan),
                                    np.where(ok, self.z_t, np.nan)])
        return MlFit(position.reshape(*self.batch, 3),
                     no_fix.astype(np.int64).reshape(self.batch), bias.reshape(self.batch),
                     cost.reshape(self.batch))

    def cost(self, position_enu_m: FloatArray, unknown_pl0: bool = False) -> FloatArray:
        """The sum of squared log residuals (batch) at ``position_enu_m`` (batch, 3), its
        (east, north); NaN where the position is."""
        xy = kernel_array(np.nan_to_num(
            np.broadcast_to(position_enu_m[..., :2], (*self.batch, 2))).reshape(-1, 2))
        cost = np.empty(len(self.z_t))
        ml_kernel.costs(self._anchors, self._log_range, self._weight, self.z_t, self.count, xy,
                        unknown_pl0, cost)
        return np.where(np.isfinite(position_enu_m).all(axis=-1), cost.reshape(self.batch),
                        np.nan)


def log_cost(anchors_enu_m: FloatArray, ranges_m: FloatArray, position_enu_m: FloatArray,
             unknown_pl0: bool = False) -> FloatArray:
    """The negative log-likelihood (sum of squared log residuals, ...) at ``position_enu_m``
    (..., 3, its up taken as the known target altitude)."""
    batch = np.broadcast_shapes(ranges_m.shape[:-1], position_enu_m.shape[:-1])
    ranges = np.broadcast_to(ranges_m, (*batch, ranges_m.shape[-1]))
    problem = MlProblem.of(anchors_enu_m, ranges, position_enu_m[..., 2])
    return problem.cost(position_enu_m, unknown_pl0)


def refine_ml(anchors_enu_m: FloatArray, ranges_m: FloatArray,
              starts_enu_m: Sequence[FloatArray], target_up_m: npt.ArrayLike, *,
              area: AreaBox | None = None, unknown_pl0: bool = False,
              weights: FloatArray | None = None) -> MlFit:
    """ML estimate from the likeliest of ``starts_enu_m`` (each (..., 3); NaN = no start).

    ``anchors_enu_m`` (S, 3) shared by the batch or (..., S, 3); ``ranges_m`` (..., S) with NaN
    for a missing reading; ``weights`` (..., S) of 0 or 1 leave anchors out. See
    :meth:`MlProblem.solve` for the cases without a fix.
    """
    problem = MlProblem.of(anchors_enu_m, ranges_m, target_up_m, weights)
    return problem.solve(starts_enu_m, area=area, unknown_pl0=unknown_pl0)


def warm_up() -> None:
    """Compile (on a cold numba cache, seconds) or load (tenths of a second) ML's solver, so
    that a live flight does not pay it at its first ML estimate (``localization.warm_up``
    does every estimator's)."""
    anchors = np.array([[0.0, 0.0, 10.0], [50.0, 0.0, 10.0], [0.0, 50.0, 10.0],
                        [50.0, 50.0, 10.0]])
    ranges = np.linalg.norm(anchors - np.array([20.0, 30.0, 0.0]), axis=1)
    start = np.array([25.0, 25.0, 0.0])
    refine_ml(anchors, ranges, (start,), 0.0, area=AreaBox((0.0, 0.0), (1.0, 0.0), 50.0, 50.0))
    log_cost(anchors, ranges, start)


def misfit(anchors_enu_m: FloatArray, ranges_m: FloatArray, position_enu_m: FloatArray,
           exponent: float, sigma_db: float) -> FloatArray:
    """Mean squared dB residual of the readings at ``position_enu_m`` in units of sigma^2 (...):
    about 1 where the position explains the readings, far above where it contradicts them
    (an estimate pinned at the wrong corner); NaN without a position, 0 without shadowing."""
    batch = np.broadcast_shapes(ranges_m.shape[:-1], position_enu_m.shape[:-1])
    if sigma_db == 0:
        return np.zeros(batch)
    beta = sigma_db * math.log(10.0) / (10.0 * exponent)  # sigma of ln(rho)
    count = np.maximum((~np.isnan(ranges_m)).sum(axis=-1), 1)
    return np.asarray(log_cost(anchors_enu_m, ranges_m, position_enu_m) / (count * beta**2))


def pl0_correction_db(log_bias: npt.ArrayLike, exponent: float) -> FloatArray:
    """dB to add to the assumed PL0 (eq. 1) so that it matches the fitted bias c."""
    return np.asarray(-10.0 * exponent * np.asarray(log_bias) / math.log(10.0))
