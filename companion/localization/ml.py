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
north. The solver is Levenberg-Marquardt (Marquardt's diagonal scaling), vectorised over a
flattened batch; elements that have converged leave the working set. With an ``area``, every
step is clipped into it (a projected step), so the estimate never leaves the survey area.
``scipy.optimize.least_squares`` solves the same problem one estimate at a time (the tests use
it as the reference); the Monte Carlo needs millions of estimates, hence this batched solver.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from companion.localization.area import AreaBox
from companion.localization.lls import NoFix

FloatArray = npt.NDArray[np.float64]

MAX_ITERATIONS = 30
STEP_TOLERANCE_M = 1e-3
"""An element has converged once an accepted step moves it less than this (metres) ..."""
RELATIVE_COST_TOLERANCE = 1e-10
"""... or lowers its cost by less than this fraction."""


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


@dataclass
class _Problem:
    """The flattened batch: anchors (S, 3) shared or (B, S, 3), log ranges and weights (B, S),
    target altitudes (B,)."""

    anchors: FloatArray
    log_range: FloatArray
    weight: FloatArray
    z_t: FloatArray
    unknown_pl0: bool

    def take(self, rows: npt.NDArray[np.int64]) -> _Problem:
        """The sub-problem of batch rows ``rows``."""
        anchors = self.anchors if self.anchors.ndim == 2 else self.anchors[rows]
        return _Problem(anchors, self.log_range[rows], self.weight[rows], self.z_t[rows],
                        self.unknown_pl0)

    def residuals(self, xy: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """ln d_i - ln rho_i (B, S) at horizontal positions ``xy`` (B, 2), with the offsets
        east and north from the anchors and 1 / d_i^2 (B, S)."""
        ax, ay, az = (self.anchors[..., d] for d in range(3))
        dx = xy[:, 0:1] - ax
        dy = xy[:, 1:2] - ay
        dz = self.z_t[:, None] - az
        d2 = np.maximum(dx * dx + dy * dy + dz * dz, 1e-6)
        return 0.5 * np.log(d2) - self.log_range, dx, dy, 1.0 / d2

    def cost(self, xy: FloatArray) -> FloatArray:
        """The weighted sum of squared residuals (B,) alone, the offset c fitted if unknown."""
        r = self.residuals(xy)[0]
        w = self.weight
        if self.unknown_pl0:
            r = r - ((w * r).sum(axis=1) / np.maximum(w.sum(axis=1), 1e-300))[:, None]
        return np.asarray((w * r * r).sum(axis=1))

    def evaluate(self, xy: FloatArray) -> _Local:
        """Cost, gradient and Hessians at horizontal positions ``xy`` (B, 2), reduced over the
        anchors (the (B, S) intermediates are not kept)."""
        r, dx, dy, inv = self.residuals(xy)
        w = self.weight
        jx, jy = dx * inv, dy * inv  # d r_i / d (east, north)
        wjx, wjy = w * jx, w * jy
        gn = [(wjx * jx).sum(axis=1), (wjx * jy).sum(axis=1), (wjy * jy).sum(axis=1)]
        bias = np.zeros(len(xy))
        if self.unknown_pl0:
            # variable projection of the offset c: r - mean r, J - mean J (weighted)
            total = np.maximum(w.sum(axis=1), 1e-300)
            bias = (w * r).sum(axis=1) / total
            r = r - bias[:, None]
            mx, my = wjx.sum(axis=1) / total, wjy.sum(axis=1) / total
            gn = [gn[0] - total * mx * mx, gn[1] - total * mx * my, gn[2] - total * my * my]
        wr = w * r
        # second derivatives of r_i: (d^2 I - 2 g g^T) / d^4 horizontally
        wr_inv = wr * inv
        newton = [gn[0] + (wr_inv * (1.0 - 2.0 * dx * jx)).sum(axis=1),
                  gn[1] - 2.0 * (wr_inv * dx * jy).sum(axis=1),
                  gn[2] + (wr_inv * (1.0 - 2.0 * dy * jy)).sum(axis=1)]
        return _Local(cost=(wr * r).sum(axis=1), grad=((wr * jx).sum(axis=1),
                                                        (wr * jy).sum(axis=1)),
                      gauss_newton=tuple(gn), newton=tuple(newton), bias=bias)


@dataclass
class _Local:
    """Per batch row (B,): the cost sum w r^2, its half gradient, the Gauss-Newton (Fisher)
    and Newton half Hessians as (xx, xy, yy), and the fitted bias c."""

    cost: FloatArray
    grad: tuple[FloatArray, FloatArray]
    gauss_newton: tuple[FloatArray, ...]
    newton: tuple[FloatArray, ...]
    bias: FloatArray

    def take(self, keep: npt.NDArray[np.bool_]) -> _Local:
        """The rows where ``keep``."""
        return _Local(self.cost[keep], (self.grad[0][keep], self.grad[1][keep]),
                      tuple(h[keep] for h in self.gauss_newton),
                      tuple(h[keep] for h in self.newton), self.bias[keep])

    def where(self, better: npt.NDArray[np.bool_], other: _Local) -> _Local:
        """``other`` where ``better``, else self."""
        def pick(a: FloatArray, b: FloatArray) -> FloatArray:
            return np.where(better, b, a)
        return _Local(pick(self.cost, other.cost),
                      (pick(self.grad[0], other.grad[0]), pick(self.grad[1], other.grad[1])),
                      tuple(pick(a, b) for a, b in zip(self.gauss_newton, other.gauss_newton,
                                                       strict=True)),
                      tuple(pick(a, b) for a, b in zip(self.newton, other.newton, strict=True)),
                      pick(self.bias, other.bias))

    def singular(self) -> npt.NDArray[np.bool_]:
        """The Fisher information has fewer than two independent directions."""
        xx, xy, yy = self.gauss_newton
        return np.asarray(xx * yy - xy * xy <= 1e-10 * np.maximum(xx + yy, 1e-300) ** 2)


def log_cost(anchors_enu_m: FloatArray, ranges_m: FloatArray, position_enu_m: FloatArray,
             unknown_pl0: bool = False) -> FloatArray:
    """The negative log-likelihood (sum of squared log residuals, ...) at ``position_enu_m``
    (..., 3, its up taken as the known target altitude)."""
    problem, batch = _flatten(anchors_enu_m, ranges_m, position_enu_m[..., 2], None, unknown_pl0)
    xy = np.nan_to_num(position_enu_m[..., :2].reshape(-1, 2))
    cost = problem.cost(xy).reshape(batch)
    return np.where(np.isfinite(position_enu_m).all(axis=-1), cost, np.nan)


def refine_ml(anchors_enu_m: FloatArray, ranges_m: FloatArray,
              starts_enu_m: Sequence[FloatArray], target_up_m: npt.ArrayLike, *,
              area: AreaBox | None = None, unknown_pl0: bool = False,
              weights: FloatArray | None = None) -> MlFit:
    """ML estimate from the likeliest of ``starts_enu_m`` (each (..., 3); NaN = no start).

    ``anchors_enu_m`` (S, 3) shared by the batch or (..., S, 3); ``ranges_m`` (..., S) with NaN
    for a missing reading; ``weights`` (..., S) of 0 or 1 leave anchors out. Fewer usable
    anchors than unknowns + 1 (3, or 4 with PL0 unknown), or no start, give
    ``TOO_FEW_ANCHORS``; an information matrix without two
    independent directions at the solution gives ``COLLINEAR``.
    """
    batch = ranges_m.shape[:-1]
    z_t = np.broadcast_to(np.asarray(target_up_m, dtype=float), batch)
    problem, _ = _flatten(anchors_enu_m, ranges_m, z_t, weights, unknown_pl0)
    candidates = [np.array(np.broadcast_to(s[..., :2], (*batch, 2)).reshape(-1, 2))
                  for s in starts_enu_m]
    if area is not None:
        candidates = [area.clip(c) for c in candidates]
    has_start = np.zeros(len(problem.z_t), dtype=bool)
    for c in candidates:
        has_start |= np.isfinite(c).all(axis=1)
    usable = (problem.weight > 0).sum(axis=1)
    no_fix = np.where((usable < 3 + unknown_pl0) | ~has_start, NoFix.TOO_FEW_ANCHORS,
                      NoFix.FIX)
    xy = np.full((len(no_fix), 2), np.nan)
    cost, bias = np.full(len(no_fix), np.nan), np.zeros(len(no_fix))
    active = np.flatnonzero(no_fix == NoFix.FIX)
    if active.size:
        sub = problem.take(active)
        best_xy, best = _evaluated(sub, candidates[0][active])
        for c in candidates[1:]:
            start, local = _evaluated(sub, c[active])
            better = local.cost < best.cost
            best_xy = np.where(better[:, None], start, best_xy)
            best = best.where(better, local)
        xy[active], cost[active], bias[active], singular = _levenberg_marquardt(
            sub, best_xy, best, area)
        no_fix[active[singular]] = NoFix.COLLINEAR
    ok = no_fix == NoFix.FIX
    position = np.column_stack([np.where(ok[:, None], xy, np.nan), np.where(ok, z_t.ravel(),
                                                                            np.nan)])
    return MlFit(position.reshape(*batch, 3), no_fix.astype(np.int64).reshape(batch),
                 bias.reshape(batch), cost.reshape(batch))


def _evaluated(problem: _Problem, start: FloatArray) -> tuple[FloatArray, _Local]:
    """A start (B, 2) and its evaluation, with cost +inf where the start is NaN."""
    local = problem.evaluate(np.nan_to_num(start))
    local.cost = np.where(np.isfinite(start).all(axis=1), local.cost, np.inf)
    return start, local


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


def _flatten(anchors: FloatArray, ranges: FloatArray, z_t: npt.ArrayLike,
             weights: FloatArray | None, unknown_pl0: bool) -> tuple[_Problem, tuple[int, ...]]:
    """The batch as a :class:`_Problem` with rows B = prod(batch)."""
    batch = ranges.shape[:-1]
    size = ranges.shape[-1]
    flat_ranges = ranges.reshape(-1, size)
    weight = (~np.isnan(flat_ranges)).astype(float)
    if weights is not None:
        weight = weight * np.broadcast_to(weights, ranges.shape).reshape(-1, size)
    safe = np.where(weight > 0, flat_ranges, 1.0)
    log_range = np.log(np.maximum(safe, 1e-6))
    flat_anchors = anchors if anchors.ndim == 2 else anchors.reshape(-1, size, 3)
    z = np.broadcast_to(np.asarray(z_t, dtype=float), batch).reshape(-1)
    return _Problem(flat_anchors, log_range, weight, z, unknown_pl0), batch


def _levenberg_marquardt(problem: _Problem, xy: FloatArray, local: _Local,
                         area: AreaBox | None
                         ) -> tuple[FloatArray, FloatArray, FloatArray, npt.NDArray[np.bool_]]:
    """Iterate every row from ``xy`` (where ``local`` was evaluated) to convergence; returns
    positions, costs, biases and a singular flag.

    Steps are Newton's (exact second derivatives: the residuals are large under shadowing, where
    Gauss-Newton converges only linearly) where its Hessian is positive definite, else
    Gauss-Newton's, damped Levenberg-Marquardt style by mu times the Gauss-Newton diagonal. The
    working arrays hold only the rows still iterating.
    """
    out_xy, out_cost, out_bias = xy.copy(), np.zeros(len(xy)), np.zeros(len(xy))
    singular = np.zeros(len(xy), dtype=bool)
    rows = np.arange(len(xy))
    sub = problem
    damping = np.full(len(xy), 1e-6)
    for iteration in range(MAX_ITERATIONS + 1):
        if iteration == MAX_ITERATIONS:
            done = np.ones(len(rows), dtype=bool)
        else:
            trial = xy + _damped_step(local, damping, xy, area)
            if area is not None:
                trial = area.clip(trial)
            at_trial = sub.evaluate(trial)
            better = at_trial.cost <= local.cost
            moved = np.hypot(*(trial - xy).T)
            small_gain = local.cost - at_trial.cost <= RELATIVE_COST_TOLERANCE * local.cost
            xy = np.where(better[:, None], trial, xy)
            local = local.where(better, at_trial)
            damping = np.where(better, damping * 0.1, np.maximum(damping, 1e-4) * 10.0)
            done = (better & ((moved < STEP_TOLERANCE_M) | small_gain)) | (damping > 1e8)
            if not done.any():
                continue
        finished = rows[done]
        out_xy[finished], out_cost[finished] = xy[done], local.cost[done]
        out_bias[finished], singular[finished] = local.bias[done], local.singular()[done]
        keep = ~done
        if not keep.any():
            break
        rows, xy, damping, local = rows[keep], xy[keep], damping[keep], local.take(keep)
        sub = sub.take(np.flatnonzero(keep))
    return out_xy, out_cost, out_bias, singular


def _damped_step(local: _Local, damping: FloatArray, xy: FloatArray,
                 area: AreaBox | None) -> FloatArray:
    """The step (B, 2): -(H + mu diag(H_GN))^-1 g, H Newton's where positive definite.

    With an area, the step is taken in the area's (along, across) axes, and a coordinate at
    its bound whose descent points outward is held (an active set), so a target on the edge
    converges along it instead of being clipped back every step.
    """
    n_xx, n_xy, n_yy = local.newton
    g_xx, g_xy, g_yy = local.gauss_newton
    newton_ok = (n_xx > 0) & (n_xx * n_yy - n_xy * n_xy > 0)
    h = [np.where(newton_ok, n_xx, g_xx) + damping * g_xx + 1e-12,
         np.where(newton_ok, n_xy, g_xy),
         np.where(newton_ok, n_yy, g_yy) + damping * g_yy + 1e-12]
    g = list(local.grad)
    if area is not None:
        (c, s), (c2, s2) = area.along, area.across
        g = [c * g[0] + s * g[1], c2 * g[0] + s2 * g[1]]
        h = [c * c * h[0] + 2 * c * s * h[1] + s * s * h[2],
             c * c2 * h[0] + (c * s2 + s * c2) * h[1] + s * s2 * h[2],
             c2 * c2 * h[0] + 2 * c2 * s2 * h[1] + s2 * s2 * h[2]]
        uv = area.to_local(xy)
        tol = 1e-9 * max(area.width_m, area.height_m)
        held = [((uv[:, k] <= tol) & (g[k] > 0)) | ((uv[:, k] >= size - tol) & (g[k] < 0))
                for k, size in enumerate((area.width_m, area.height_m))]
        # a held coordinate drops out of the system: zero its coupling, keep its diagonal
        h[1] = np.where(held[0] | held[1], 0.0, h[1])
        g = [np.where(held[k], 0.0, g[k]) for k in range(2)]
    det = h[0] * h[2] - h[1] * h[1]
    step = -np.column_stack([(h[2] * g[0] - h[1] * g[1]) / det, (h[0] * g[1] - h[1] * g[0]) / det])
    if area is None:
        return step
    return np.column_stack([step[:, 0] * c + step[:, 1] * c2, step[:, 0] * s + step[:, 1] * s2])
