"""An honest error for a fix: the posterior of the emitter's position about the estimate.

The CRLB (:mod:`~companion.localization.bounds`) is a floor: at 4 dB of shadowing a fix is
often several bounds away (a wrong side of a row, a pinned corner, the bend of the likelihood
far from the anchors). What covers the real error is the posterior of the emitter's (east,
north) position given every reading so far, under the model the estimators assume (eq. 1 with
the mission's exponent, PL0 and sigma, independent log-normal shadowing) and a flat prior over
the survey area grown by ``PRIOR_MARGIN`` (``SolverOptions.area``; the whole plane without
it):

    p(x | rho) ~ exp(-sum_k (ln rho_k - ln d_k(x))^2 / (2 beta^2)),  beta = sigma ln 10 / (10 n)

(with PL0 unknown, ML-PL0, the log offset is integrated out under a flat prior, which leaves the
residuals about their mean). For ANY estimator's fix x_hat, the circle about x_hat holding 95 %
of that posterior holds the emitter in 95 % of flights drawn from the prior: the posterior's
mass of a region chosen from the data is, averaged over the flights, the probability that the
region holds the emitter. So one computation serves every strategy, the paper's eight too;
their estimate only moves the circle's centre.

It is computed on a ``POSTERIOR_GRID`` x ``POSTERIOR_GRID`` grid (cell centres) over a window
about the posterior's mode (ML refined from the estimate), ``WINDOW_SIGMAS`` times the CRLB's
largest standard deviation there, clipped to the survey area; the distances are from the
estimate, wherever it lies.
Outputs:

* ``radius95_m``: the 95 % quantile of |x - x_hat| under the posterior (the circle, not the
  ellipse: one number a team can draw);
* ``covariance_m2``: E[(x - x_hat)(x - x_hat)^T | rho], the (east, north) mean-square error
  matrix about the estimate (it includes the estimate's offset from the posterior's centre), and
  its trace's root the predicted RMS error.

The model's sigma is raised by the fit's residual chi-square where the readings disagree with it
(``beta^2 max(1, chi2_min / dof)`` with dof = readings - 2, or - 3 with PL0 unknown, once dof >=
``MIN_DOF``), so a channel noisier than assumed widens the region instead of hiding in it.

Where an estimator gives its own covariance instead (ML-CH's sandwich), the 95 % radius is the
radius of the circle about the estimate holding 95 % of the zero-mean bivariate normal of that
covariance (:func:`~companion.localization.circular_error.circle_radius_m`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np
import numpy.typing as npt

from companion.localization.area import AreaBox
from companion.localization.bounds import covariance_bound_m2, fisher_information
from companion.localization.fix import SolverOptions
from companion.localization.ml import refine_ml
from companion.localization.strategies import History, Strategy
from companion.localization.tracker import TrackerStep

FloatArray = npt.NDArray[np.float64]

COVERAGE = 0.95
"""The share of the posterior (or of the normal) the stated radius holds."""
POSTERIOR_GRID = 31
"""Grid points per side of the posterior window."""
WINDOW_SIGMAS = 8.0
"""Half-width of the window in the CRLB's largest standard deviation at the fix."""
PRIOR_MARGIN = 0.05
"""The flat prior's rectangle is the survey area grown by this share of its shorter side on
every side (15 m for the paper's 300 m survey): an emitter on the survey's edge, as the
target grid puts many, would otherwise have its side of the posterior cut off (coverage of edge
targets 0.83-0.92 with the bare area, 0.93-0.96 with the margin, benchmarks/coverage.py)."""
MIN_DOF = 10
"""Residual degrees of freedom from which the chi-square may raise sigma."""
_MIN_WINDOW_M = 1e-3
"""The smallest window half-width (metres): a finer posterior is a point."""

_jit = numba.njit(cache=True, error_model="numpy", nogil=True)


@dataclass(frozen=True, kw_only=True)
class ErrorModel:
    """The model the posterior assumes: eq. (1)'s ``exponent``, the shadowing ``sigma_db`` (dB)
    and whether PL0 is unknown (ML-PL0)."""

    exponent: float
    sigma_db: float
    unknown_pl0: bool = False

    @property
    def beta(self) -> float:
        """Standard deviation of ln(range) the shadowing gives (dimensionless)."""
        return self.sigma_db * math.log(10.0) / (10.0 * self.exponent)


@dataclass(frozen=True)
class PredictedError:
    """``covariance_m2`` (..., 2, 2) the mean-square error matrix about the estimate (m^2),
    ``radius95_m`` (...) the radius holding the emitter with probability ``COVERAGE``
    (metres); NaN without an estimate."""

    covariance_m2: FloatArray
    radius95_m: FloatArray

    @property
    def rms_m(self) -> FloatArray:
        """sqrt(trace(covariance)) (...), metres: the predicted RMS error."""
        return np.sqrt(np.abs(np.trace(self.covariance_m2, axis1=-2, axis2=-1)))


def error_model(exponent: float, sigma_db: float, strategy: Strategy) -> ErrorModel:
    """The posterior's model for ``strategy``'s fixes: the assumed eq. (1) exponent and
    shadowing sigma (dB), PL0 unknown where the strategy estimates it
    (``Strategy.unknown_pl0``)."""
    return ErrorModel(exponent=exponent, sigma_db=sigma_db, unknown_pl0=strategy.unknown_pl0)


def predicted_error(history: History, step: TrackerStep, options: SolverOptions,
                    model: ErrorModel) -> PredictedError:
    """The error of a tracker's reported estimate (fresh or held) given every reading of
    ``history``: :func:`posterior_error` with the survey area of ``options`` as the prior, its
    window about the posterior's mode (ML refined from the estimate, :func:`refine_ml`). The
    flight's localizer and ``benchmarks/coverage.py`` both call this."""
    estimate = step.estimate_enu_m
    if model.sigma_db == 0:
        return posterior_error(history.positions_enu_m, history.ranges_m, estimate, model,
                               options.area)
    mode = refine_ml(history.positions_enu_m, history.ranges_m, (estimate,), estimate[..., 2],
                     area=options.area, unknown_pl0=model.unknown_pl0)
    centre = np.where(mode.ok[..., None], mode.position_enu_m, estimate)
    return posterior_error(history.positions_enu_m, history.ranges_m, estimate, model,
                           options.area, centre)


def shared_predicted_error(history: History, estimates_enu_m: FloatArray,
                           options: SolverOptions, model: ErrorModel) -> PredictedError:
    """:func:`predicted_error` of several estimates (B, 3) (ENU metres; NaN rows: none) given
    the same readings, as a flight's trackers have them: one posterior, its window about the
    likeliest mode ML refines from all of them, and each estimate's circle on it (B,). The
    posterior does not depend on the estimates, so this is one grid instead of B."""
    est = np.asarray(estimates_enu_m, dtype=float).reshape(-1, 3)
    active = np.isfinite(est).all(axis=1)
    cov = np.full((len(est), 2, 2), np.nan)
    radius = np.full(len(est), np.nan)
    if not active.any():
        return PredictedError(cov, radius)
    if model.sigma_db == 0:
        return posterior_error(history.positions_enu_m, history.ranges_m, est, model,
                               options.area)
    anchors = history.positions_enu_m
    starts = tuple(est[active])
    mode = refine_ml(anchors, history.ranges_m, starts, starts[0][2], area=options.area,
                     unknown_pl0=model.unknown_pl0)
    centre = np.asarray(mode.position_enu_m if bool(mode.ok) else starts[0], dtype=float)
    half = _window_half_m(anchors, centre[None, :], model)
    frame, box = _windows(centre[None, :], half, options.area)
    if not np.isfinite(half).all():
        return PredictedError(cov, radius)
    _shared_posterior(anchors, np.log(history.ranges_m), float(starts[0][2]), frame, box[0],
                      model.beta, model.unknown_pl0, POSTERIOR_GRID, MIN_DOF, COVERAGE, est,
                      active, cov, radius)
    return PredictedError(cov, radius)


def posterior_error(anchors_enu_m: FloatArray, ranges_m: FloatArray, estimate_enu_m: FloatArray,
                    model: ErrorModel, area: AreaBox | None,
                    centre_enu_m: FloatArray | None = None) -> PredictedError:
    """The posterior's error about ``estimate_enu_m`` (..., 3) given every reading: anchors
    (N, 3) shared by the batch, ``ranges_m`` (..., N) (NaN = no reading); ENU metres.

    The window is centred on ``centre_enu_m`` (..., 3), the posterior's mode where known (the
    estimate by default): it must hold the posterior's mass, wherever the estimate lies (an LLS
    fix can lie many posterior widths from it). Without shadowing the error is 0.
    """
    estimate = np.asarray(estimate_enu_m, dtype=float)
    ranges = np.asarray(ranges_m, dtype=float)
    batch = np.broadcast_shapes(estimate.shape[:-1], ranges.shape[:-1])
    if model.sigma_db == 0:
        zero = np.where(np.isfinite(estimate).all(axis=-1), 0.0, np.nan)
        return PredictedError(np.broadcast_to(zero[..., None, None], (*batch, 2, 2)).copy(),
                              np.broadcast_to(zero, batch).copy())
    anchors = np.asarray(anchors_enu_m, dtype=float)
    est = np.broadcast_to(estimate, (*batch, 3)).reshape(-1, 3)
    log_range = np.log(np.broadcast_to(ranges, (*batch, ranges.shape[-1]))).reshape(
        -1, ranges.shape[-1])
    centre = est if centre_enu_m is None else np.broadcast_to(
        np.asarray(centre_enu_m, dtype=float), (*batch, 3)).reshape(-1, 3)
    half = _window_half_m(anchors, centre, model)
    frame, box = _windows(centre, half, area)
    cov = np.full((len(est), 2, 2), np.nan)
    radius = np.full(len(est), np.nan)
    active = np.isfinite(est).all(axis=-1) & np.isfinite(centre).all(axis=-1) & np.isfinite(half)
    _posterior_rows(anchors, log_range, est, frame, box, model.beta, model.unknown_pl0,
                    POSTERIOR_GRID, MIN_DOF, COVERAGE, active, cov, radius)
    return PredictedError(cov.reshape(*batch, 2, 2), radius.reshape(batch))


def _window_half_m(anchors: FloatArray, centre: FloatArray, model: ErrorModel) -> FloatArray:
    """Half-width of each row's window (B,), metres: WINDOW_SIGMAS x the CRLB's largest
    standard deviation at the window's centre; where the bound is singular (one row of
    anchors), twice the farthest anchor's distance, which the survey area then bounds."""
    at = np.nan_to_num(centre)
    cov = covariance_bound_m2(fisher_information(anchors, at, model.exponent, model.sigma_db,
                                                 unknown_pl0=model.unknown_pl0))
    eig = np.linalg.eigvalsh(np.nan_to_num(cov, nan=0.0))[..., -1]
    sigma = np.where(np.isnan(cov).any(axis=(-2, -1)), np.inf, np.sqrt(np.maximum(eig, 0.0)))
    reach = 2.0 * np.max(np.linalg.norm(at[:, None, :2] - anchors[None, :, :2], axis=-1), axis=1)
    return np.maximum(np.minimum(WINDOW_SIGMAS * sigma, np.maximum(reach, 1.0)), _MIN_WINDOW_M)


def _windows(centre: FloatArray, half: FloatArray,
             area: AreaBox | None) -> tuple[FloatArray, FloatArray]:
    """Each row's window: the frame (origin east, north, along east, north) (4,) and the box
    (u_lo, u_hi, v_lo, v_hi) (B, 4) in it, metres. With an area, the area's own frame and the
    square about the centre's nearest point in the area, cut to the area (the prior is flat
    inside it and 0 outside); without, ENU about the centre."""
    h = np.nan_to_num(half, posinf=0.0)
    if area is None:
        frame = np.array([0.0, 0.0, 1.0, 0.0])
        c = np.nan_to_num(centre[:, :2])
        return frame, np.stack([c[:, 0] - h, c[:, 0] + h, c[:, 1] - h, c[:, 1] + h], axis=1)
    frame = np.array([*area.corner_enu_m, *area.along])
    grow = PRIOR_MARGIN * min(area.width_m, area.height_m)
    u_lo, u_hi, v_lo, v_hi = -grow, area.width_m + grow, -grow, area.height_m + grow
    c = area.to_local(np.nan_to_num(centre))
    cu, cv = np.clip(c[:, 0], u_lo, u_hi), np.clip(c[:, 1], v_lo, v_hi)
    return frame, np.stack([np.maximum(cu - h, u_lo), np.minimum(cu + h, u_hi),
                            np.maximum(cv - h, v_lo), np.minimum(cv + h, v_hi)], axis=1)


@numba.njit(inline="always")
def _grid_cost(anchors: FloatArray, log_range: FloatArray, z_t: float, frame: FloatArray,
               box: FloatArray, unknown_pl0: bool, grid: int, east: FloatArray,
               north: FloatArray, cost: FloatArray) -> tuple[float, int]:
    """The cell centres (ENU ``east``, ``north``, metres) of a ``grid`` x ``grid`` window
    ``box`` (u_lo, u_hi, v_lo, v_hi) in ``frame``, and each cell's sum of squared log-range
    residuals (about their mean with PL0 unknown) into ``cost``; the least cost and the
    readings counted."""
    count = 0
    for k in range(anchors.shape[0]):
        if not math.isnan(log_range[k]):
            count += 1
    du, dv = (box[1] - box[0]) / grid, (box[3] - box[2]) / grid
    ae, an = frame[2], frame[3]
    best = math.inf
    for i in range(grid):
        u = box[0] + (i + 0.5) * du
        for j in range(grid):
            v = box[2] + (j + 0.5) * dv
            g = i * grid + j
            x = frame[0] + u * ae - v * an
            y = frame[1] + u * an + v * ae
            east[g], north[g] = x, y
            total, total_sq = 0.0, 0.0
            for k in range(anchors.shape[0]):
                lr = log_range[k]
                if math.isnan(lr):
                    continue
                dx, dy, dz = x - anchors[k, 0], y - anchors[k, 1], z_t - anchors[k, 2]
                r = lr - 0.5 * math.log(max(dx * dx + dy * dy + dz * dz, 1e-6))
                total += r
                total_sq += r * r
            c = total_sq - total * total / count if unknown_pl0 and count > 0 else total_sq
            cost[g] = c
            best = min(best, c)
    return best, count


@numba.njit(inline="always")
def _to_weights(cost: FloatArray, best: float, count: int, beta: float, unknown_pl0: bool,
                min_dof: int) -> float:
    """``cost`` into the posterior's unnormalised weights, in place; their sum. The residual
    chi-square raises sigma (beta, ln units), never lowers it."""
    dof = count - (3 if unknown_pl0 else 2)
    var = beta * beta
    if dof >= min_dof:
        var = max(var, best / dof)
    mass = 0.0
    for g in range(len(cost)):
        cost[g] = math.exp(-(cost[g] - best) / (2.0 * var))
        mass += cost[g]
    return mass


@numba.njit(inline="always")
def _circle(east: FloatArray, north: FloatArray, weight: FloatArray, mass: float, est_e: float,
            est_n: float, cell_m: float, coverage: float, dist: FloatArray, cov: FloatArray,
            row: int, radius: FloatArray) -> None:
    """About the estimate (``est_e``, ``est_n``): the weights' mean-square error matrix into
    ``cov[row]`` and the ``coverage`` radius into ``radius[row]`` (a cell's mass spread over
    its own width ``cell_m``: the radius interpolates into it)."""
    see, sen, snn = 0.0, 0.0, 0.0
    for g in range(len(weight)):
        oe, on = east[g] - est_e, north[g] - est_n
        dist[g] = math.sqrt(oe * oe + on * on)
        see += weight[g] * oe * oe
        sen += weight[g] * oe * on
        snn += weight[g] * on * on
    cov[row, 0, 0], cov[row, 0, 1] = see / mass, sen / mass
    cov[row, 1, 0], cov[row, 1, 1] = sen / mass, snn / mass
    held = 0.0
    for g in np.argsort(dist):
        held += weight[g]
        if held >= coverage * mass:
            over = (held - coverage * mass) / weight[g] if weight[g] > 0 else 0.0
            radius[row] = max(dist[g] + cell_m * (0.5 - over), 0.0)
            break


@_jit
def _posterior_rows(anchors: FloatArray, log_range: FloatArray, est: FloatArray,
                    frame: FloatArray, box: FloatArray, beta: float, unknown_pl0: bool,
                    grid: int, min_dof: int, coverage: float,
                    active: npt.NDArray[np.bool_], cov: FloatArray, radius: FloatArray) -> None:
    """Every ``active`` row's posterior on a ``grid`` x ``grid`` window ``box[row]`` given its
    readings ``log_range[row]``: its mean-square error matrix ``cov`` (B, 2, 2) about
    ``est[row]`` and its ``coverage`` radius (B,)."""
    points = grid * grid
    cost, east, north, dist = (np.empty(points), np.empty(points), np.empty(points),
                               np.empty(points))
    for row in range(log_range.shape[0]):
        if not active[row]:
            continue
        best, count = _grid_cost(anchors, log_range[row], est[row, 2], frame, box[row],
                                 unknown_pl0, grid, east, north, cost)
        mass = _to_weights(cost, best, count, beta, unknown_pl0, min_dof)
        cell = 0.5 * math.hypot((box[row, 1] - box[row, 0]) / grid,
                                (box[row, 3] - box[row, 2]) / grid)
        _circle(east, north, cost, mass, est[row, 0], est[row, 1], cell, coverage, dist, cov,
                row, radius)


@_jit
def _shared_posterior(anchors: FloatArray, log_range: FloatArray, z_t: float,
                      frame: FloatArray, box: FloatArray, beta: float, unknown_pl0: bool,
                      grid: int, min_dof: int, coverage: float, est: FloatArray,
                      active: npt.NDArray[np.bool_], cov: FloatArray,
                      radius: FloatArray) -> None:
    """One posterior (readings ``log_range`` (N,), window ``box`` (4,)) and every ``active``
    estimate's error about it: ``cov`` (B, 2, 2) and the ``coverage`` radius (B,)."""
    points = grid * grid
    weight, east, north, dist = (np.empty(points), np.empty(points), np.empty(points),
                                 np.empty(points))
    best, count = _grid_cost(anchors, log_range, z_t, frame, box, unknown_pl0, grid, east,
                             north, weight)
    mass = _to_weights(weight, best, count, beta, unknown_pl0, min_dof)
    cell = 0.5 * math.hypot((box[1] - box[0]) / grid, (box[3] - box[2]) / grid)
    for row in range(est.shape[0]):
        if active[row]:
            _circle(east, north, weight, mass, est[row, 0], est[row, 1], cell, coverage, dist,
                    cov, row, radius)
