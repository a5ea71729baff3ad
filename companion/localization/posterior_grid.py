"""Compiled kernels of :mod:`~companion.localization.uncertainty`: the posterior of the
emitter's (east, north) on a grid, and the circle about an estimate that holds its mass.

A window is a box (u_lo, u_hi, v_lo, v_hi) (metres) in a frame (origin east, north, along
east, north): the survey area's, or ENU. Before the fine grid, a coarse grid of the same size
over the whole prior box looks for posterior mass outside the window about the mode (the
mirror image about a near-straight row of anchors, a second bend of the likelihood, a
posterior wider than the CRLB says) and grows the window to hold every cell whose weight is
within e^-``significant`` of the likeliest (:func:`_holding_box`). Costs are sums of squared
log-range residuals (about their mean with PL0 unknown); weights exp(-(cost - least) / (2
var)).
"""

from __future__ import annotations

import math

import numba
import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]

_jit = numba.njit(cache=True, error_model="numpy", nogil=True)


@numba.njit(inline="always")
def _readings(log_range: FloatArray) -> int:
    """The readings of one row (non-NaN log ranges)."""
    count = 0
    for k in range(log_range.shape[0]):
        if not math.isnan(log_range[k]):
            count += 1
    return count


@numba.njit(inline="always")
def _point_cost(anchors: FloatArray, log_range: FloatArray, z_t: float, x: float, y: float,
                unknown_pl0: bool, count: int) -> float:
    """The sum of squared log-range residuals at ENU (``x``, ``y``, ``z_t``) (metres)."""
    total, total_sq = 0.0, 0.0
    for k in range(anchors.shape[0]):
        lr = log_range[k]
        if math.isnan(lr):
            continue
        dx, dy, dz = x - anchors[k, 0], y - anchors[k, 1], z_t - anchors[k, 2]
        r = lr - 0.5 * math.log(max(dx * dx + dy * dy + dz * dz, 1e-6))
        total += r
        total_sq += r * r
    return total_sq - total * total / count if unknown_pl0 and count > 0 else total_sq


@numba.njit(inline="always")
def _grid_cost(anchors: FloatArray, log_range: FloatArray, z_t: float, frame: FloatArray,
               box: FloatArray, unknown_pl0: bool, count: int, grid: int, east: FloatArray,
               north: FloatArray, cost: FloatArray) -> float:
    """The cell centres (ENU ``east``, ``north``, metres) of a ``grid`` x ``grid`` window
    ``box`` in ``frame`` and each cell's cost into ``cost``; the least cost."""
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
            cost[g] = _point_cost(anchors, log_range, z_t, x, y, unknown_pl0, count)
            best = min(best, cost[g])
    return best


@numba.njit(inline="always")
def _variance(best: float, count: int, beta: float, unknown_pl0: bool, min_dof: int) -> float:
    """The posterior's variance of ln(range): beta^2, raised (never lowered) by the residual
    chi-square ``best`` / dof once dof >= ``min_dof``."""
    dof = count - (3 if unknown_pl0 else 2)
    var = beta * beta
    if dof >= min_dof:
        var = max(var, best / dof)
    return var


@numba.njit(inline="always")
def _to_weights(cost: FloatArray, best: float, var: float) -> float:
    """``cost`` into the posterior's unnormalised weights, in place; their sum."""
    mass = 0.0
    for g in range(len(cost)):
        cost[g] = math.exp(-(cost[g] - best) / (2.0 * var))
        mass += cost[g]
    return mass


@numba.njit(inline="always")
def _holding_box(anchors: FloatArray, log_range: FloatArray, z_t: float, frame: FloatArray,
                 box: FloatArray, prior: FloatArray, centre: FloatArray, beta: float,
                 unknown_pl0: bool, count: int, grid: int, min_dof: int, significant: float,
                 east: FloatArray, north: FloatArray, cost: FloatArray,
                 out: FloatArray) -> None:
    """The window that holds the posterior's mass into ``out`` (4,): ``box`` (about the mode
    ``centre``, ENU) grown to every cell of a coarse grid over ``prior`` that lies outside it
    with a weight above e^-``significant`` of the likeliest (the least of the coarse cells and
    the mode), cut to ``prior``; ``box`` itself where it already spans ``prior``."""
    out[:] = box
    if box[0] <= prior[0] and box[1] >= prior[1] and box[2] <= prior[2] and box[3] >= prior[3]:
        return
    best = min(_grid_cost(anchors, log_range, z_t, frame, prior, unknown_pl0, count, grid,
                          east, north, cost),
               _point_cost(anchors, log_range, z_t, centre[0], centre[1], unknown_pl0, count))
    limit = 2.0 * _variance(best, count, beta, unknown_pl0, min_dof) * significant
    du, dv = (prior[1] - prior[0]) / grid, (prior[3] - prior[2]) / grid
    for i in range(grid):
        u = prior[0] + (i + 0.5) * du
        for j in range(grid):
            v = prior[2] + (j + 0.5) * dv
            inside = box[0] <= u <= box[1] and box[2] <= v <= box[3]
            if inside or cost[i * grid + j] - best > limit:
                continue
            out[0], out[1] = min(out[0], u - 0.5 * du), max(out[1], u + 0.5 * du)
            out[2], out[3] = min(out[2], v - 0.5 * dv), max(out[3], v + 0.5 * dv)
    out[0], out[1] = max(out[0], prior[0]), min(out[1], prior[1])
    out[2], out[3] = max(out[2], prior[2]), min(out[3], prior[3])


@numba.njit(inline="always")
def _posterior(anchors: FloatArray, log_range: FloatArray, z_t: float, frame: FloatArray,
               box: FloatArray, prior: FloatArray, centre: FloatArray, beta: float,
               unknown_pl0: bool, grid: int, min_dof: int, significant: float,
               east: FloatArray, north: FloatArray, weight: FloatArray,
               window: FloatArray) -> tuple[float, float]:
    """One row's posterior: its cells (``east``, ``north``) and weights ``weight`` on the
    window that holds its mass (``window``); their sum and the half-diagonal of a cell
    (metres)."""
    count = _readings(log_range)
    _holding_box(anchors, log_range, z_t, frame, box, prior, centre, beta, unknown_pl0, count,
                 grid, min_dof, significant, east, north, weight, window)
    best = _grid_cost(anchors, log_range, z_t, frame, window, unknown_pl0, count, grid, east,
                      north, weight)
    mass = _to_weights(weight, best, _variance(best, count, beta, unknown_pl0, min_dof))
    cell = 0.5 * math.hypot((window[1] - window[0]) / grid, (window[3] - window[2]) / grid)
    return mass, cell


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
def posterior_rows(anchors: FloatArray, log_range: FloatArray, est: FloatArray,
                   centre: FloatArray, frame: FloatArray, box: FloatArray, prior: FloatArray,
                   beta: float, unknown_pl0: bool, grid: int, min_dof: int, significant: float,
                   coverage: float, active: npt.NDArray[np.bool_], cov: FloatArray,
                   radius: FloatArray) -> None:
    """Every ``active`` row's posterior given its readings ``log_range[row]`` (window
    ``box[row]`` about the mode ``centre[row]``, prior box ``prior[row]``): its mean-square
    error matrix ``cov`` (B, 2, 2) about ``est[row]`` and its ``coverage`` radius (B,)."""
    points = grid * grid
    weight, east, north, dist = (np.empty(points), np.empty(points), np.empty(points),
                                 np.empty(points))
    window = np.empty(4)
    for row in range(log_range.shape[0]):
        if not active[row]:
            continue
        mass, cell = _posterior(anchors, log_range[row], est[row, 2], frame, box[row],
                                prior[row], centre[row], beta, unknown_pl0, grid, min_dof,
                                significant, east, north, weight, window)
        _circle(east, north, weight, mass, est[row, 0], est[row, 1], cell, coverage, dist, cov,
                row, radius)


@_jit
def shared_posterior(anchors: FloatArray, log_range: FloatArray, z_t: float,
                     centre: FloatArray, frame: FloatArray, box: FloatArray, prior: FloatArray,
                     beta: float, unknown_pl0: bool, grid: int, min_dof: int,
                     significant: float, coverage: float, est: FloatArray,
                     active: npt.NDArray[np.bool_], cov: FloatArray,
                     radius: FloatArray) -> None:
    """One posterior (readings ``log_range`` (N,), window ``box`` (4,) about the mode
    ``centre``, prior box ``prior``) and every ``active`` estimate's error about it: ``cov``
    (B, 2, 2) and the ``coverage`` radius (B,)."""
    points = grid * grid
    weight, east, north, dist = (np.empty(points), np.empty(points), np.empty(points),
                                 np.empty(points))
    window = np.empty(4)
    mass, cell = _posterior(anchors, log_range, z_t, frame, box, prior, centre, beta,
                            unknown_pl0, grid, min_dof, significant, east, north, weight,
                            window)
    for row in range(est.shape[0]):
        if active[row]:
            _circle(east, north, weight, mass, est[row, 0], est[row, 1], cell, coverage, dist,
                    cov, row, radius)
