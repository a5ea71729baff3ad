"""The compiled core of :mod:`companion.localization.ml`: the dB-domain cost and its derivatives,
and a Levenberg-Marquardt solve, one batch row at a time.

Each row is one estimate: anchors ``(A, S, 3)`` in ENU metres (A = 1 shared by the batch, or one
set per row), log measured ranges ``ln rho_i`` and weights ``(B, S)``, the known target altitude
``z_t (B,)``; only the first ``count`` of the S anchors are used (the buffers of a problem grown
anchor by anchor are longer). The residual of anchor i at a horizontal position (x, y) is

    r_i = ln d_i - ln rho_i - c,   d_i = |(x, y, z_t) - a_i|

with c = 0 (PL0 known) or the weighted mean of ``ln d_i - ln rho_i`` (PL0 unknown: the offset
eliminated in closed form, variable projection). The cost is ``sum w_i r_i^2``. Written as scalar
loops compiled by numba: the Monte Carlo solves millions of estimates and the live loop one at a
time, and a fused loop over the anchors costs one pass where array code made some fifty.
"""

from __future__ import annotations

import math

import numba
import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]

MAX_ITERATIONS = 30
STEP_TOLERANCE_M = 1e-3
"""A row has converged once an accepted step moves it less than this (metres) ..."""
RELATIVE_COST_TOLERANCE = 1e-10
"""... or lowers its cost by less than this fraction."""
SAME_POINT_M = 1e-9
"""A start this close (metres, each axis) to a cached position is that position."""
UNDAMPED = 1e-2
"""A step damped at most this much (mu) is all but Newton's own: one shorter than
``STEP_TOLERANCE_M`` ends the iteration without another evaluation."""
MIN_DISTANCE_SQ_M2 = 1e-6
"""Squared distances are floored here so that an anchor at the target has a finite log."""

_jit = numba.njit(cache=True, error_model="numpy", nogil=True)


@numba.njit(inline="always")
def _row_anchors(anchors: FloatArray, b: int) -> FloatArray:
    """Row ``b``'s anchors (S, 3): the batch's shared set or its own."""
    return anchors[0 if anchors.shape[0] == 1 else b]


@numba.njit(inline="always", error_model="numpy")  # a call here cost a third of the speed
def _anchor_residual(a: FloatArray, i: int, log_range: float, z_t: float, x: float,
                     y: float) -> tuple[float, float, float, float]:
    """Anchor ``a[i]`` seen from (x, y, z_t): the east and north offsets (metres), the floored
    squared distance (m^2) and the residual ln d_i - ln rho_i before the offset c."""
    dx, dy, dz = x - a[i, 0], y - a[i, 1], z_t - a[i, 2]
    d2 = max(dx * dx + dy * dy + dz * dz, MIN_DISTANCE_SQ_M2)
    return dx, dy, d2, 0.5 * math.log(d2) - log_range


@numba.njit(inline="always", error_model="numpy")
def _anchor_terms(w: float, dx: float, dy: float, d2: float,
                  r: float) -> tuple[float, float, float, float, float, float, float, float,
                                  float, float, float]:
    """One anchor's additive share of the local model (weight ``w``, offsets and squared
    distance from it, residual ``r``): w r^2, w r J (2), w J J^T (xx, xy, yy), w r d^2r/dp^2
    (xx, xy, yy), and w J (2, to centre J when c is fitted), with J = d r / d (east, north)."""
    inv = 1.0 / d2
    jx, jy = dx * inv, dy * inv
    wr = w * r
    # second derivatives of r: (d^2 I - 2 g g^T) / d^4 horizontally
    return (wr * r, wr * jx, wr * jy, w * jx * jx, w * jx * jy, w * jy * jy,
            wr * inv * (1.0 - 2.0 * dx * jx), -2.0 * wr * inv * dx * jy,
            wr * inv * (1.0 - 2.0 * dy * jy), w * jx, w * jy)


@_jit
def _offset(anchors: FloatArray, b: int, log_range: FloatArray, weight: FloatArray,
            z_t: float, x: float, y: float, unknown_pl0: bool, count: int) -> float:
    """The fitted offset c of row ``b`` at (x, y): 0 when PL0 is known."""
    if not unknown_pl0:
        return 0.0
    a = _row_anchors(anchors, b)
    total, weighted = 0.0, 0.0
    for i in range(count):
        w = weight[b, i]
        if w == 0.0:
            continue
        total += w
        weighted += w * _anchor_residual(a, i, log_range[b, i], z_t, x, y)[3]
    return weighted / max(total, 1e-300)


@_jit
def row_cost(anchors: FloatArray, b: int, log_range: FloatArray, weight: FloatArray,
             z_t: float, x: float, y: float, unknown_pl0: bool, count: int) -> float:
    """``sum w_i r_i^2`` of row ``b`` at (x, y)."""
    c = _offset(anchors, b, log_range, weight, z_t, x, y, unknown_pl0, count)
    a = _row_anchors(anchors, b)
    cost = 0.0
    for i in range(count):
        w = weight[b, i]
        if w == 0.0:
            continue
        r = _anchor_residual(a, i, log_range[b, i], z_t, x, y)[3] - c
        cost += w * r * r
    return cost


@_jit
def row_local(anchors: FloatArray, b: int, log_range: FloatArray, weight: FloatArray,
              z_t: float, x: float, y: float, unknown_pl0: bool, count: int,
              out: FloatArray) -> None:
    """The local model of row ``b`` at (x, y) into ``out`` (10,): cost, half gradient (2),
    Gauss-Newton (Fisher) half Hessian (xx, xy, yy), Newton half Hessian (xx, xy, yy), c."""
    c = _offset(anchors, b, log_range, weight, z_t, x, y, unknown_pl0, count)
    a = _row_anchors(anchors, b)
    cost = gx = gy = 0.0
    fxx = fxy = fyy = 0.0  # sum w J J^T
    sx = sy = total = 0.0  # sum w J, sum w (to centre J when c is fitted)
    hxx = hxy = hyy = 0.0  # sum w r d^2 r / dp^2
    for i in range(count):
        w = weight[b, i]
        if w == 0.0:
            continue
        dx, dy, d2, r = _anchor_residual(a, i, log_range[b, i], z_t, x, y)
        t = _anchor_terms(w, dx, dy, d2, r - c)
        cost += t[0]
        gx += t[1]
        gy += t[2]
        fxx += t[3]
        fxy += t[4]
        fyy += t[5]
        hxx += t[6]
        hxy += t[7]
        hyy += t[8]
        sx += t[9]
        sy += t[10]
        total += w
    if unknown_pl0:
        # variable projection of c: the Jacobian centred on its weighted mean
        total = max(total, 1e-300)
        fxx -= sx * sx / total
        fxy -= sx * sy / total
        fyy -= sy * sy / total
    out[0], out[1], out[2] = cost, gx, gy
    out[3], out[4], out[5] = fxx, fxy, fyy
    out[6], out[7], out[8] = fxx + hxx, fxy + hxy, fyy + hyy
    out[9] = c


@_jit
def _clip(x: float, y: float, area: FloatArray) -> tuple[float, float]:
    """(x, y) moved to the nearest point of the area (corner e, n, along e, n, width, height)."""
    px, py = x - area[0], y - area[1]
    ce, sn = area[2], area[3]
    u = min(max(px * ce + py * sn, 0.0), area[4])
    v = min(max(-px * sn + py * ce, 0.0), area[5])
    return area[0] + u * ce - v * sn, area[1] + u * sn + v * ce


@_jit
def _damped_step(local: FloatArray, damping: float, x: float, y: float,
                 area: FloatArray) -> tuple[float, float]:
    """The step -(H + mu diag(H_GN))^-1 g, H Newton's where positive definite, else
    Gauss-Newton's.

    With an area (``area`` of length 6; empty without), the step is taken in the area's
    (along, across) axes, and a coordinate at its bound whose descent points outward is held
    (an active set), so a target on the edge converges along it instead of being clipped back
    every step.
    """
    g0, g1 = local[1], local[2]
    f_xx, f_xy, f_yy = local[3], local[4], local[5]
    n_xx, n_xy, n_yy = local[6], local[7], local[8]
    if n_xx > 0.0 and n_xx * n_yy - n_xy * n_xy > 0.0:
        h0, h1, h2 = n_xx, n_xy, n_yy
    else:
        h0, h1, h2 = f_xx, f_xy, f_yy
    h0 += damping * f_xx + 1e-12
    h2 += damping * f_yy + 1e-12
    if area.shape[0] == 0:
        det = h0 * h2 - h1 * h1
        return -(h2 * g0 - h1 * g1) / det, -(h0 * g1 - h1 * g0) / det
    c, s = area[2], area[3]  # along = (c, s), across = (-s, c)
    g0, g1 = c * g0 + s * g1, -s * g0 + c * g1
    h0, h1, h2 = (c * c * h0 + 2 * c * s * h1 + s * s * h2,
                  -c * s * h0 + (c * c - s * s) * h1 + s * c * h2,
                  s * s * h0 - 2 * s * c * h1 + c * c * h2)
    px, py = x - area[0], y - area[1]
    u, v = px * c + py * s, -px * s + py * c
    tol = 1e-9 * max(area[4], area[5])
    held_u = (u <= tol and g0 > 0.0) or (u >= area[4] - tol and g0 < 0.0)
    held_v = (v <= tol and g1 > 0.0) or (v >= area[5] - tol and g1 < 0.0)
    # a held coordinate drops out of the system: zero its coupling, keep its diagonal
    if held_u or held_v:
        h1 = 0.0
    if held_u:
        g0 = 0.0
    if held_v:
        g1 = 0.0
    det = h0 * h2 - h1 * h1
    su, sv = -(h2 * g0 - h1 * g1) / det, -(h0 * g1 - h1 * g0) / det
    return su * c - sv * s, su * s + sv * c


@_jit
def _singular(local: FloatArray) -> bool:
    """The Fisher information has fewer than two independent directions."""
    xx, xy, yy = local[3], local[4], local[5]
    return xx * yy - xy * xy <= 1e-10 * max(xx + yy, 1e-300) ** 2


@_jit
def solve_rows(anchors: FloatArray, log_range: FloatArray, weight: FloatArray, z_t: FloatArray,
               count: int, starts: FloatArray, active: npt.NDArray[np.bool_],
               unknown_pl0: bool, area: FloatArray, xy: FloatArray, cost: FloatArray,
               bias: FloatArray, singular: npt.NDArray[np.bool_], cache: FloatArray,
               cache_count: npt.NDArray[np.int64]) -> None:
    """Levenberg-Marquardt (Marquardt's diagonal scaling) for every ``active`` row, from the
    likeliest of its ``starts`` (C, B, 2) (NaN = none; an active row has one), into ``xy``
    (B, 2), ``cost``, ``bias`` and ``singular`` (B,).

    With PL0 known, each row's final local model and position are kept in ``cache`` (B, 12),
    valid for its first ``cache_count`` anchors (:func:`extend_cache` adds one): when the
    first start is that position (the previous estimate, as the estimators pass it), its local
    model is taken from there instead of from every anchor again.

    Steps are Newton's (exact second derivatives: the residuals are large under shadowing,
    where Gauss-Newton converges only linearly) where its Hessian is positive definite, else
    Gauss-Newton's, damped by mu times the Gauss-Newton diagonal. With an ``area`` every trial
    point is clipped into it.
    """
    local = np.empty(12)
    trial = np.empty(12)
    for b in range(log_range.shape[0]):
        if not active[b]:
            continue
        cached = (not unknown_pl0 and cache_count[b] == count
                  and abs(starts[0, b, 0] - cache[b, 10]) <= SAME_POINT_M
                  and abs(starts[0, b, 1] - cache[b, 11]) <= SAME_POINT_M)
        if cached:
            local[:] = cache[b]
        _likeliest_start(anchors, b, log_range, weight, z_t[b], starts, unknown_pl0, count,
                         local, cached)
        x, y = local[10], local[11]
        damping = 1e-6
        for _ in range(MAX_ITERATIONS):
            dx, dy = _damped_step(local, damping, x, y, area)
            tx, ty = x + dx, y + dy
            if area.shape[0] != 0:
                tx, ty = _clip(tx, ty, area)
            if damping <= UNDAMPED and math.hypot(tx - x, ty - y) < STEP_TOLERANCE_M:
                break  # the (all but undamped) step from here is negligible: converged
            row_local(anchors, b, log_range, weight, z_t[b], tx, ty, unknown_pl0, count,
                      trial)
            if trial[0] <= local[0]:
                small_gain = local[0] - trial[0] <= RELATIVE_COST_TOLERANCE * local[0]
                x, y = tx, ty
                local[:10] = trial[:10]
                damping *= 0.1
                if small_gain:
                    break
            else:
                damping = max(damping, 1e-4) * 10.0
                if damping > 1e8:
                    break
        xy[b, 0], xy[b, 1] = x, y
        cost[b], bias[b], singular[b] = local[0], local[9], _singular(local)
        if not unknown_pl0:
            cache[b, :10] = local[:10]
            cache[b, 10], cache[b, 11] = x, y
            cache_count[b] = count


@_jit
def _likeliest_start(anchors: FloatArray, b: int, log_range: FloatArray, weight: FloatArray,
                     z_t: float, starts: FloatArray, unknown_pl0: bool, count: int,
                     local: FloatArray, first_cached: bool) -> None:
    """The local model (``row_local``) at the likeliest of row ``b``'s starts into
    ``local[:10]``, the start itself into ``local[10:12]``; the first start wins a tie. The
    first finite start gets the local model at once (in a flight or the Monte Carlo it is the
    previous estimate, usually the best), or has it in ``local`` already (``first_cached``);
    later ones are compared by their cost."""
    x = y = math.nan
    best = math.inf
    other = False  # a later start beat the first: its local model is still to be taken
    for k in range(starts.shape[0]):
        sx, sy = starts[k, b, 0], starts[k, b, 1]
        if math.isnan(sx) or math.isnan(sy):
            continue
        if math.isnan(x):
            if first_cached:
                sx, sy = local[10], local[11]
            else:
                row_local(anchors, b, log_range, weight, z_t, sx, sy, unknown_pl0, count,
                          local)
            x, y, best = sx, sy, local[0]
        else:
            at = row_cost(anchors, b, log_range, weight, z_t, sx, sy, unknown_pl0, count)
            if at < best:
                x, y, best, other = sx, sy, at, True
    if other:
        row_local(anchors, b, log_range, weight, z_t, x, y, unknown_pl0, count, local)
    local[10], local[11] = x, y


@_jit
def extend_cache(anchors: FloatArray, log_range: FloatArray, weight: FloatArray,
                 z_t: FloatArray, index: int, cache: FloatArray,
                 cache_count: npt.NDArray[np.int64]) -> None:
    """Add anchor ``index``, just appended, to every cached local model that holds the
    anchors before it (PL0 known: the model is a sum over anchors, taken at the cached
    position)."""
    for b in range(log_range.shape[0]):
        if cache_count[b] != index:
            continue
        cache_count[b] = index + 1
        w = weight[b, index]
        if w == 0.0:
            continue
        a = _row_anchors(anchors, b)
        dx, dy, d2, r = _anchor_residual(a, index, log_range[b, index], z_t[b], cache[b, 10],
                                         cache[b, 11])
        t = _anchor_terms(w, dx, dy, d2, r)
        for k in range(6):
            cache[b, k] += t[k]
        for k in range(3):
            cache[b, 6 + k] += t[3 + k] + t[6 + k]  # Newton = Fisher + curvature


@_jit
def costs(anchors: FloatArray, log_range: FloatArray, weight: FloatArray, z_t: FloatArray,
          count: int, xy: FloatArray, unknown_pl0: bool, out: FloatArray) -> None:
    """``sum w_i r_i^2`` (B,) of every row at ``xy`` (B, 2) into ``out``."""
    for b in range(log_range.shape[0]):
        out[b] = row_cost(anchors, b, log_range, weight, z_t[b], xy[b, 0], xy[b, 1],
                          unknown_pl0, count)
