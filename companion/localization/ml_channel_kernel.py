"""The compiled core of :mod:`companion.localization.ml_channel`: the robust fit of position and
channel, one batch row at a time, and its sandwich covariance.

Arrays as in :mod:`~companion.localization.ml_kernel`: anchors ``(A, S, 3)`` ENU metres (A = 1
shared by the batch, or one set per row), log measured ranges ``y_i = ln rho_i`` and 0/1 weights
``(B, S)``, the known target altitude ``z_t (B,)``, the first ``count`` anchors used. The
residual of anchor i at a horizontal position p = (x, y) with channel (a, b) is

    r_i = y_i - a - b L_i,   L_i = ln d_i(p),   d_i = |(x, y, z_t) - anchor_i|

and the fit minimises sum_i v_i r_i^2 with v_i the robust (Huber IRLS) weights. (a, b) enter
linearly: at each p they are the weighted regression of y on [1, L] (variable projection), and
the step in p uses the reduced Hessian (the Schur complement of the (a, b) block, exact for the
projected cost).
"""

from __future__ import annotations

import math

import numba
import numpy as np
import numpy.typing as npt

from companion.localization.ml_kernel import (
    MIN_DISTANCE_SQ_M2,
    RELATIVE_COST_TOLERANCE,
    STEP_TOLERANCE_M,
    _clip,
    _damped_step,
    _row_anchors,
    _singular,
)

FloatArray = npt.NDArray[np.float64]

HUBER_K = 1.345
"""Huber's threshold in robust standard deviations (95 % efficiency under Gaussian noise)."""
MAD_TO_SIGMA = 1.4826
"""sigma = 1.4826 x the median absolute residual for Gaussian residuals."""
SCALE_FLOOR_LN = 1e-4
"""The robust scale (ln units; 0.0009 dB at alpha = 2) never falls below this, so noise-free
readings keep a finite Huber threshold."""
MAX_INNER = 30
MAX_OUTER = 12
SCALE_TOLERANCE = 1e-3
"""The IRLS ends once the scale moves by less than this fraction and the position by less
than ``STEP_TOLERANCE_M``."""
MAX_LAG_CLASSES = 30
"""The correlogram of :func:`correlogram_decorrelation_m` spans at most this many lag classes."""
SUBCLASSES = 16
"""Sub-classes per lag class: the pair distances E_q(dc) is summed over (w / 16 apart)."""
DC_PASSES = 12
"""At most this many secant steps to dc's fixed point (each an O(n^2) absorption and a fit)."""
DC_TOLERANCE = 0.01
"""dc's fixed point is reached when a step moves log dc by less than this (1 %)."""
DC_GRID = 24
"""Points of the log-dc grid before the golden-section refinement."""
DC_SAFETY_FACTOR = 1.5
"""An estimated dc is used at this multiple of the correlogram's (a calibrated factor, the last
resort issue 13 allows): one survey's estimate errs short exactly where the error is large
(the fit absorbs the slow part of the field), so the region at the estimate covers 0.86-0.89.
Fitted on benchmarks/channel_unknown.py seed 1 (40 trials x 25 targets, six worlds: 1.5 gives
0.930-0.963) and checked on held-out seeds and targets (docs/localization.md)."""
GOLDEN_STEPS = 20
"""Golden-section steps refining log dc (the bracket shrinks 0.618^20 ~ 7e-5 of a grid step)."""
LOCAL_SIZE = 14
"""local: cost, half gradient (2), reduced GN Hessian (3), reduced Newton Hessian (3), a, b,
weighted spread of L (ln units), x, y."""

_jit = numba.njit(cache=True, error_model="numpy", nogil=True)


@numba.njit(inline="always")
def _schur(m: tuple[float, float, float, float], ak: float, bk: float, al: float,
           bl: float) -> float:
    """[ak, bk] M_tt^-1 [al, bl]^T with M_tt = [[s0, s1], [s1, s2]], ``m`` = (s0, s1, s2,
    1 / det M_tt)."""
    return (m[2] * ak * al - m[1] * (ak * bl + bk * al) + m[0] * bk * bl) * m[3]


@numba.njit(inline="always")
def _row_spans(spans: FloatArray, b: int) -> FloatArray:
    """Row ``b``'s anchor spans (S,): the batch's shared set or its own."""
    return spans[0 if spans.shape[0] == 1 else b]


@_jit
def row_local(anchors: FloatArray, b: int, log_range: FloatArray, v: FloatArray, z_t: float,
              x: float, y: float, count: int, out: FloatArray) -> None:
    """The projected local model of row ``b`` at (x, y) with weights ``v`` (S,) into ``out``
    (layout :data:`LOCAL_SIZE`; the first nine entries as ``ml_kernel.row_local`` lays them)."""
    an = _row_anchors(anchors, b)
    s0 = s1 = s2 = t0 = t1 = 0.0
    for i in range(count):
        w = v[i]
        if w == 0.0:
            continue
        ln_d = _ln_distance(an, i, x, y, z_t)
        s0 += w
        s1 += w * ln_d
        s2 += w * ln_d * ln_d
        t0 += w * log_range[b, i]
        t1 += w * log_range[b, i] * ln_d
    s0 = max(s0, 1e-300)
    sxx = max(s2 - s1 * s1 / s0, 0.0)
    slope = (t1 - s1 * t0 / s0) / sxx if sxx > 1e-300 else 0.0
    icept = (t0 - slope * s1) / s0
    cost = gx = gy = 0.0
    mxx = mxy = myy = 0.0  # b^2 sum v u u^T, u = dL/dp
    pax = pay = pbx = pby = 0.0  # GN cross terms with (a, b): b sum v u, b sum v L u
    nax = nay = nbx = nby = 0.0  # Newton cross terms: GN's plus sum v r d^2 r / dp db
    hxx = hxy = hyy = 0.0  # sum v r d^2 r / dp^2 = -b sum v r d^2 L / dp^2
    for i in range(count):
        w = v[i]
        if w == 0.0:
            continue
        dx, dy, dz = x - an[i, 0], y - an[i, 1], z_t - an[i, 2]
        d2 = max(dx * dx + dy * dy + dz * dz, MIN_DISTANCE_SQ_M2)
        ln_d = 0.5 * math.log(d2)
        r = log_range[b, i] - icept - slope * ln_d
        inv = 1.0 / d2
        ux, uy = dx * inv, dy * inv
        wr = w * r
        cost += wr * r
        gx -= slope * wr * ux  # half gradient: sum v r dr/dp, dr/dp = -b u
        gy -= slope * wr * uy
        mxx += w * ux * ux
        mxy += w * ux * uy
        myy += w * uy * uy
        pax += w * ux
        pay += w * uy
        pbx += w * ln_d * ux
        pby += w * ln_d * uy
        nbx -= wr * ux  # d^2 r / dp db = -u
        nby -= wr * uy
        # d^2 L / dp^2 = (d^2 I - 2 g g^T) / d^4 horizontally
        hxx -= slope * wr * inv * (1.0 - 2.0 * dx * ux)
        hxy += slope * wr * inv * 2.0 * dx * uy
        hyy -= slope * wr * inv * (1.0 - 2.0 * dy * uy)
    b2 = slope * slope
    mxx, mxy, myy = b2 * mxx, b2 * mxy, b2 * myy
    pax, pay, pbx, pby = slope * pax, slope * pay, slope * pbx, slope * pby
    nax, nay = pax, pay
    nbx += pbx
    nby += pby
    det = s0 * sxx
    m = (s0, s1, s2, 1.0 / det if det > 1e-300 else 0.0)
    # the Schur complement of the (a, b) block: reduced = M_pp - M_pt M_tt^-1 M_tp
    out[0], out[1], out[2] = cost, gx, gy
    out[3] = mxx - _schur(m, pax, pbx, pax, pbx)
    out[4] = mxy - _schur(m, pax, pbx, pay, pby)
    out[5] = myy - _schur(m, pay, pby, pay, pby)
    out[6] = mxx + hxx - _schur(m, nax, nbx, nax, nbx)
    out[7] = mxy + hxy - _schur(m, nax, nbx, nay, nby)
    out[8] = myy + hyy - _schur(m, nay, nby, nay, nby)
    out[9], out[10], out[11] = icept, slope, math.sqrt(sxx / s0)


@_jit
def _lm(anchors: FloatArray, b: int, log_range: FloatArray, v: FloatArray, z_t: float,
        count: int, area: FloatArray, local: FloatArray, trial: FloatArray) -> None:
    """Levenberg-Marquardt in (x, y) from ``local[12:14]`` (its model in ``local``) with the
    weights ``v`` fixed; the result into ``local``. A step shorter than ``STEP_TOLERANCE_M`` is
    still taken (if it lowers the cost) and ends the iteration."""
    x, y = local[12], local[13]
    damping = 1e-6
    for _ in range(MAX_INNER):
        dx, dy = _damped_step(local, damping, x, y, area)
        tx, ty = x + dx, y + dy
        if area.shape[0] != 0:
            tx, ty = _clip(tx, ty, area)
        short = math.hypot(tx - x, ty - y) < STEP_TOLERANCE_M
        row_local(anchors, b, log_range, v, z_t, tx, ty, count, trial)
        if trial[0] <= local[0]:
            small_gain = local[0] - trial[0] <= RELATIVE_COST_TOLERANCE * local[0]
            x, y = tx, ty
            local[:12] = trial[:12]
            damping *= 0.1
            if small_gain or short:
                break
        else:
            if short:
                break
            damping = max(damping, 1e-4) * 10.0
            if damping > 1e8:
                break
    local[12], local[13] = x, y


@numba.njit(inline="always", error_model="numpy")
def _ln_distance(an: FloatArray, i: int, x: float, y: float, z_t: float) -> float:
    """ln of the 3D distance (metres) from anchor ``i`` to (x, y, z_t), floored near 0."""
    dx, dy, dz = x - an[i, 0], y - an[i, 1], z_t - an[i, 2]
    return 0.5 * math.log(max(dx * dx + dy * dy + dz * dz, MIN_DISTANCE_SQ_M2))


@_jit
def _residuals(anchors: FloatArray, b: int, log_range: FloatArray, usable: FloatArray,
               z_t: float, x: float, y: float, icept: float, slope: float, count: int,
               out: FloatArray) -> int:
    """The residuals r_i of the usable anchors, packed into ``out``; returns how many."""
    an = _row_anchors(anchors, b)
    k = 0
    for i in range(count):
        if usable[i] == 0.0:
            continue
        ln_d = _ln_distance(an, i, x, y, z_t)
        out[k] = log_range[b, i] - icept - slope * ln_d
        k += 1
    return k


@_jit
def _mad_scale(packed: FloatArray, n: int) -> float:
    """1.4826 median |r| of ``packed[:n]``, floored at ``SCALE_FLOOR_LN``."""
    if n == 0:
        return SCALE_FLOOR_LN
    return max(MAD_TO_SIGMA * np.median(np.abs(packed[:n])), SCALE_FLOOR_LN)


@_jit
def _huber_weights(anchors: FloatArray, b: int, log_range: FloatArray, usable: FloatArray,
                   z_t: float, x: float, y: float, icept: float, slope: float, scale: float,
                   count: int, v: FloatArray) -> None:
    """IRLS weights psi(u) / u = min(1, k / |u|), u = r / scale, of the usable anchors."""
    an = _row_anchors(anchors, b)
    limit = HUBER_K * scale
    for i in range(count):
        if usable[i] == 0.0:
            v[i] = 0.0
            continue
        ln_d = _ln_distance(an, i, x, y, z_t)
        r = abs(log_range[b, i] - icept - slope * ln_d)
        v[i] = 1.0 if r <= limit else limit / r


@_jit
def robust_row(anchors: FloatArray, b: int, log_range: FloatArray, usable: FloatArray,
               z_t: float, count: int, x0: float, y0: float, scale0: float, area: FloatArray,
               v: FloatArray, packed: FloatArray, local: FloatArray,
               trial: FloatArray) -> float:
    """The Huber M-estimate of row ``b`` from (x0, y0), its scale re-estimated (MAD of the
    residuals) at every IRLS pass; ``scale0`` (NaN = none) weights the first pass. Leaves the
    final model in ``local`` and the weights in ``v``; returns the scale (ln units)."""
    row_local(anchors, b, log_range, usable, z_t, x0, y0, count, local)
    local[12], local[13] = x0, y0
    scale = scale0
    if math.isnan(scale):
        v[:count] = usable[:count]
    else:
        _huber_weights(anchors, b, log_range, usable, z_t, x0, y0, local[9], local[10], scale,
                       count, v)
        row_local(anchors, b, log_range, v, z_t, x0, y0, count, local)
    for _ in range(MAX_OUTER):
        px, py = local[12], local[13]
        _lm(anchors, b, log_range, v, z_t, count, area, local, trial)
        n = _residuals(anchors, b, log_range, usable, z_t, local[12], local[13], local[9],
                       local[10], count, packed)
        new_scale = _mad_scale(packed, n)
        moved = math.hypot(local[12] - px, local[13] - py)
        settled = (not math.isnan(scale) and moved < STEP_TOLERANCE_M
                   and abs(new_scale - scale) <= SCALE_TOLERANCE * scale)
        scale = new_scale
        _huber_weights(anchors, b, log_range, usable, z_t, local[12], local[13], local[9],
                       local[10], scale, count, v)
        row_local(anchors, b, log_range, v, z_t, local[12], local[13], count, local)
        if settled:
            break
    return scale


@_jit
def huber_profile(anchors: FloatArray, b: int, log_range: FloatArray, usable: FloatArray,
                  z_t: float, x: float, y: float, scale: float, count: int, v: FloatArray,
                  local: FloatArray) -> float:
    """sum_i rho(r_i / scale) at (x, y) with (a, b) minimising it (IRLS in (a, b) only),
    rho(u) = u^2 / 2 for |u| <= k, k |u| - k^2 / 2 beyond."""
    v[:count] = usable[:count]
    row_local(anchors, b, log_range, v, z_t, x, y, count, local)
    for _ in range(MAX_OUTER):
        icept, slope = local[9], local[10]
        _huber_weights(anchors, b, log_range, usable, z_t, x, y, icept, slope, scale, count, v)
        row_local(anchors, b, log_range, v, z_t, x, y, count, local)
        if (abs(local[9] - icept) <= 1e-12 * (1.0 + abs(icept))
                and abs(local[10] - slope) <= 1e-12 * (1.0 + abs(slope))):
            break
    an = _row_anchors(anchors, b)
    total = 0.0
    for i in range(count):
        if usable[i] == 0.0:
            continue
        ln_d = _ln_distance(an, i, x, y, z_t)
        u = abs(log_range[b, i] - local[9] - local[10] * ln_d) / scale
        total += 0.5 * u * u if u <= HUBER_K else HUBER_K * u - 0.5 * HUBER_K * HUBER_K
    return total


@_jit
def _ls_cost(anchors: FloatArray, b: int, log_range: FloatArray, usable: FloatArray,
             z_t: float, x: float, y: float, count: int, local: FloatArray) -> float:
    """The projected least-squares cost at (x, y) (to rank starts)."""
    row_local(anchors, b, log_range, usable, z_t, x, y, count, local)
    return local[0]


@_jit
def solve_rows(anchors: FloatArray, log_range: FloatArray, weight: FloatArray,
               z_t: FloatArray, count: int, starts: FloatArray, scale0: FloatArray,
               active: npt.NDArray[np.bool_], area: FloatArray, out: FloatArray) -> None:
    """The robust fit of every ``active`` row from the likeliest (least-squares cost) of its
    ``starts`` (C, B, 2), NaN = none, into ``out`` (B, 8): x, y, a, b, scale (ln units),
    Huber cost at that scale, spread of L, 1 where the reduced information is singular."""
    size = log_range.shape[1]
    v = np.empty(size)
    usable = np.empty(size)
    packed = np.empty(size)
    local = np.empty(LOCAL_SIZE)
    trial = np.empty(LOCAL_SIZE)
    for b in range(log_range.shape[0]):
        if not active[b]:
            continue
        usable[:count] = weight[b, :count]
        x0 = y0 = math.nan
        best = math.inf
        for k in range(starts.shape[0]):
            sx, sy = starts[k, b, 0], starts[k, b, 1]
            if math.isnan(sx) or math.isnan(sy):
                continue
            at = _ls_cost(anchors, b, log_range, usable, z_t[b], sx, sy, count, local)
            if at < best or math.isnan(x0):
                x0, y0, best = sx, sy, at
        scale = robust_row(anchors, b, log_range, usable, z_t[b], count, x0, y0, scale0[b],
                           area, v, packed, local, trial)
        x, y = local[12], local[13]
        out[b, 0], out[b, 1], out[b, 2], out[b, 3] = x, y, local[9], local[10]
        out[b, 4] = scale
        out[b, 5] = huber_profile(anchors, b, log_range, usable, z_t[b], x, y, scale, count, v,
                                  trial)
        out[b, 6] = local[11]
        out[b, 7] = 1.0 if _singular(local) else 0.0


@_jit
def profile_costs(anchors: FloatArray, log_range: FloatArray, weight: FloatArray,
                  z_t: FloatArray, count: int, xy: FloatArray, scale: FloatArray,
                  active: npt.NDArray[np.bool_], out: FloatArray) -> None:
    """The Huber cost (:func:`huber_profile`) of every ``active`` row at ``xy`` (B, 2) with
    ``scale`` (B,) into ``out`` (B,)."""
    size = log_range.shape[1]
    v = np.empty(size)
    usable = np.empty(size)
    local = np.empty(LOCAL_SIZE)
    for b in range(log_range.shape[0]):
        if not active[b]:
            continue
        usable[:count] = weight[b, :count]
        out[b] = huber_profile(anchors, b, log_range, usable, z_t[b], xy[b, 0], xy[b, 1],
                               scale[b], count, v, local)


@_jit
def sandwich_rows(anchors: FloatArray, spans: FloatArray, log_range: FloatArray,
                  weight: FloatArray,
                  z_t: FloatArray, count: int, fit: FloatArray, decorrelation_m: FloatArray,
                  active: npt.NDArray[np.bool_], cov: FloatArray, info: FloatArray,
                  used_dc: FloatArray) -> None:
    """The sandwich covariance A^-1 B A^-1 (B, 4, 4) of (x, y, a, b) of every ``active`` row's
    ``fit`` (B, >= 5: x, y, a, b, scale), and the reduced Huber information ``info`` (B, 2, 2)
    of the position (1/m^2, the curvature of sum rho(r / s)).

    A = sum_i psi'(u_i) J_i J_i^T, B = s^2 kappa sum_ij R_ij J_i J_j^T with J_i = dr_i /
    d(x, y, a, b), u_i = r_i / s, kappa = sum psi(u_i)^2 / (n - tr(A^-1 B / (s^2 kappa)))
    (the residuals' degrees of freedom, n - 4 when independent) and R_ij the correlation of
    the shadowing's means over anchor i's and j's spans (``spans`` (A, S), metres of travel
    each anchor averages, 0 = a point reading), Gudmundson's exp(-|s - t| / dc) averaged over
    both (:func:`segment_covariance` over the anchors' 3D distance, normalised by the two
    spans' own; exp(-|p_i - p_j| / dc) between points). ``decorrelation_m``
    (B,) gives dc; 0 = independent, NaN = estimated from the psi-scores
    (``DC_SAFETY_FACTOR`` x :func:`correlogram_decorrelation_m`), the value used into
    ``used_dc``.
    """
    size = log_range.shape[1]
    jac = np.empty((size, 4))
    psi = np.empty(size)
    dpsi = np.empty(size)
    index = np.empty(size, dtype=np.int64)
    own = np.empty(size)
    apart = np.empty(size)
    a_mat = np.empty((4, 4))
    a_inv = np.empty((4, 4))
    b_mat = np.empty((4, 4))
    for row in range(log_range.shape[0]):
        if not active[row]:
            continue
        an = _row_anchors(anchors, row)
        sp = _row_spans(spans, row)
        x, y, icept, slope, scale = fit[row, 0], fit[row, 1], fit[row, 2], fit[row, 3], \
            fit[row, 4]
        n = 0
        for i in range(count):
            if weight[row, i] == 0.0:
                continue
            dx, dy, dz = x - an[i, 0], y - an[i, 1], z_t[row] - an[i, 2]
            d2 = max(dx * dx + dy * dy + dz * dz, MIN_DISTANCE_SQ_M2)
            ln_d = 0.5 * math.log(d2)
            u = (log_range[row, i] - icept - slope * ln_d) / scale
            psi[n] = min(max(u, -HUBER_K), HUBER_K)
            dpsi[n] = 1.0 if abs(u) <= HUBER_K else 0.0
            jac[n, 0], jac[n, 1] = -slope * dx / d2, -slope * dy / d2
            jac[n, 2], jac[n, 3] = -1.0, -ln_d
            index[n] = i
            n += 1
        kappa = 0.0
        for k in range(n):
            kappa += psi[k] * psi[k]
        a_mat[:] = 0.0
        for k in range(n):
            for p in range(4):
                for q in range(4):
                    a_mat[p, q] += dpsi[k] * jac[k, p] * jac[k, q]
        if n < 5 or not abs(np.linalg.det(a_mat)) > 0.0:
            cov[row] = np.nan
            info[row] = np.nan
            used_dc[row] = np.nan
            continue
        a_inv[:] = np.linalg.inv(a_mat)
        dc = decorrelation_m[row]
        if math.isnan(dc):
            dc = DC_SAFETY_FACTOR * correlogram_decorrelation_m(an, sp, index[:n], psi[:n],
                                                                dpsi[:n], jac[:n], a_inv)
        used_dc[row] = dc
        b_mat[:] = 0.0
        for k in range(n):
            for p in range(4):
                for q in range(4):
                    b_mat[p, q] += jac[k, p] * jac[k, q]
        if dc > 0.0:
            _own_variances(sp, index[:n], dc, own)
            for k in range(n):  # apart: exp(-h / dc) apart_k apart_m (segment_covariance)
                apart[k] = _sinhc(0.5 * sp[index[k]] / dc) / math.sqrt(own[k])
            for k in range(n):
                pk = an[index[k]]
                for m in range(k + 1, n):
                    pm = an[index[m]]
                    h = math.sqrt((pk[0] - pm[0]) ** 2 + (pk[1] - pm[1]) ** 2
                                  + (pk[2] - pm[2]) ** 2)
                    if h > 40.0 * dc:
                        continue  # exp(-40) of a term: nothing
                    if h >= 0.5 * (sp[index[k]] + sp[index[m]]):
                        rho = math.exp(-h / dc) * apart[k] * apart[m]
                    else:
                        rho = segment_covariance(h, sp[index[k]], sp[index[m]],
                                                 dc) / math.sqrt(own[k] * own[m])
                    for p in range(4):
                        for q in range(4):
                            b_mat[p, q] += rho * (jac[k, p] * jac[m, q] + jac[m, p] * jac[k, q])
        # degrees of freedom of the residuals: tr((I - P) R) = n - tr(A^-1 B) (n - 4 when
        # independent; fewer when correlated, where the fit absorbs part of the shadowing)
        dof = float(n)
        for p in range(4):
            for q in range(4):
                dof -= a_inv[p, q] * b_mat[q, p]
        kappa /= max(dof, 1.0)
        for p in range(4):
            for q in range(4):
                total = 0.0
                for k in range(4):
                    for m in range(4):
                        total += a_inv[p, k] * b_mat[k, m] * a_inv[m, q]
                cov[row, p, q] = scale * scale * kappa * total
        # the reduced (a, b profiled) Huber curvature of the position: A's Schur complement / s^2
        m4 = (a_mat[2, 2], a_mat[2, 3], a_mat[3, 3],
              1.0 / (a_mat[2, 2] * a_mat[3, 3] - a_mat[2, 3] ** 2))
        for p in range(2):
            for q in range(2):
                info[row, p, q] = (a_mat[p, q] - _schur(m4, a_mat[p, 2], a_mat[p, 3], a_mat[q, 2],
                                                        a_mat[q, 3])) / (scale * scale)


@_jit
def correlogram_decorrelation_m(an: FloatArray, spans: FloatArray,
                                index: npt.NDArray[np.int64], psi: FloatArray,
                                dpsi: FloatArray, jac: FloatArray, a_inv: FloatArray) -> float:
    """Gudmundson's dc (metres; 0 = independent) of the shadowing behind a fit's psi-scores
    ``psi`` (n,) at the anchors ``an[index]`` (ENU metres) of ``spans[index]`` (metres of
    travel averaged, 0 = points; the correlation of :func:`sandwich_rows`), by weighted
    least squares on their correlogram over pairwise distance, the fit's absorption of the
    shadowing accounted for.

    Lag classes of width w (the median step between consecutive anchors, metres): class 0 the
    anchors themselves, class q >= 1 the pairs w (q - 1/2) <= h < w (q + 1/2) (closer pairs
    in class 1), up to half the largest pair distance (at most ``MAX_LAG_CLASSES``). With S_q
    the sum of psi_i psi_j over class q and N_q its pair count, the fitted model is

        E[S_q] = s^2 T_q(dc),   T_q = sum_(i,j in q) [(I - H) E (I - H)^T]_ij,

    E_ij the correlation at lag h_ij (exp(-h_ij / dc) between points; in S_q's model the
    spans taken all at their median) and H = J A^-1 J^T D the fit's hat matrix (J the Jacobian rows
    ``jac`` (n, 4), D = diag(``dpsi``), ``a_inv`` = (J^T D J)^-1): the residuals r = (I - H) e
    of a shadowing e ~ N(0, s^2 E) (linearised), so the lags lose what the fit (offset,
    exponent and position) absorbed, the residual degrees of freedom. It minimises
    sum_q (S_q - s^2 T_q)^2 / N_q (the correlogram's squared misfit weighted by pair counts)
    over s^2 >= 0 in closed form and log dc in [w / 20, 3 x the largest pair distance] (a grid
    and a golden-section refinement) with the absorption taken at a trial dc: dc is the fixed
    point of that map (secant steps, ``DC_PASSES``, ``DC_TOLERANCE``); at the lower bound it is
    0. O(n^2) a step."""
    n = len(psi)
    if n < 6:
        return 0.0
    gaps = np.empty(n - 1)
    for k in range(n - 1):
        gaps[k] = _distance(an[index[k]], an[index[k + 1]])
    width = np.median(gaps)
    pairs = n * (n - 1) // 2
    lag = np.empty(pairs)
    longest = 0.0
    p = 0
    for i in range(n):
        for j in range(i + 1, n):
            lag[p] = _distance(an[index[i]], an[index[j]])
            longest = max(longest, lag[p])
            p += 1
    if not width > 0.0 or not longest > width:
        return 0.0
    classes = min(int(0.5 * longest / width + 0.5), MAX_LAG_CLASSES)
    if classes < 2:
        return 0.0
    # per class: the psi products and pair counts; per sub-class (width w / SUBCLASSES) the
    # counts, so E_q(dc) is a short sum
    total = np.zeros(classes + 1)
    pair_count = np.zeros(classes + 1)
    sub_count = np.zeros((classes + 1) * SUBCLASSES)
    which = np.full(pairs, -1, dtype=np.int64)
    total[0], pair_count[0] = np.sum(psi * psi), float(n)
    p = 0
    for i in range(n):
        for j in range(i + 1, n):
            q = max(int(lag[p] / width + 0.5), 1)
            if q <= classes:
                which[p] = q
                total[q] += psi[i] * psi[j]
                pair_count[q] += 1.0
                sub_count[min(int(lag[p] / width * SUBCLASSES),
                              len(sub_count) - 1)] += 1.0
            p += 1
    sub_class = np.empty(len(sub_count), dtype=np.int64)
    sub_lag = np.empty(len(sub_count))
    for sub in range(len(sub_count)):
        sub_lag[sub] = (sub + 0.5) * width / SUBCLASSES
        sub_class[sub] = max(int(sub_lag[sub] / width + 0.5), 1)
    low, high = math.log(width / 20.0), math.log(3.0 * longest)
    span = np.median(spans[index])
    absorbed = np.zeros(classes + 1)
    # the fixed point log dc = g(log dc), g the fit with the absorption at its argument,
    # found by secant steps from g(independent) (plain iteration creeps up it slowly)
    _absorption_m(an, spans, index, dpsi, jac, a_inv, lag, which, 0.0, absorbed)
    x_old = _best_log_dc(total, pair_count, sub_count, sub_class, sub_lag, n, span, absorbed,
                         low, high)
    if x_old <= low + 1e-9:
        return 0.0
    _absorption_m(an, spans, index, dpsi, jac, a_inv, lag, which, math.exp(x_old), absorbed)
    x = _best_log_dc(total, pair_count, sub_count, sub_class, sub_lag, n, span, absorbed, low,
                     high)
    f_old = x - x_old
    for _ in range(DC_PASSES):
        if abs(x - x_old) < DC_TOLERANCE:
            break
        _absorption_m(an, spans, index, dpsi, jac, a_inv, lag, which, math.exp(x), absorbed)
        g = _best_log_dc(total, pair_count, sub_count, sub_class, sub_lag, n, span, absorbed,
                         low, high)
        f = g - x
        if abs(f) < DC_TOLERANCE:
            x = g
            break
        step = -f * (x - x_old) / (f - f_old) if f != f_old else f
        x_old, f_old = x, f
        x = min(max(x + min(max(step, -1.0), 1.0), low), high)
    return 0.0 if x <= low + 1e-9 else math.exp(x)


@numba.njit(inline="always")
def _distance(a: FloatArray, b: FloatArray) -> float:
    """|a - b| of two ENU points (metres)."""
    return math.sqrt((a[0] - b[0]) ** 2 + (a[1] - b[1]) ** 2 + (a[2] - b[2]) ** 2)


@numba.njit(inline="always")
def _sinhc(x: float) -> float:
    """sinh(x) / x (1 at 0)."""
    return 1.0 if x < 1e-8 else math.sinh(x) / x


@numba.njit(inline="always")
def _phi(x: float, dc: float) -> float:
    """Phi(x) = int_0^|x| (|x| - u) exp(-u / dc) du = dc^2 (exp(-|x| / dc) - 1 + |x| / dc), the
    double antiderivative of the exponential correlation (metres^2)."""
    y = abs(x) / dc
    return dc * dc * (math.expm1(-y) + y)


@_jit
def segment_covariance(h: float, span_i: float, span_j: float, dc: float) -> float:
    """The double average of exp(-|s - t| / dc) over two collinear segments of ``span_i`` and
    ``span_j`` metres (0 = a point) whose centres are ``h`` metres apart (dc > 0, metres): the
    covariance, per unit variance of the field, of the field's means over them.

    Apart (h >= (span_i + span_j) / 2) it is exp(-h / dc) sinhc(span_i / 2dc) sinhc(span_j / 2dc)
    (sinhc x = sinh x / x); overlapping, [Phi(b_i - a_j) - Phi(a_i - a_j) - Phi(b_i - b_j)
    + Phi(a_i - b_j)] / (span_i span_j) with the segments [a, b] and :func:`_phi`. One
    segment's own: 2 (dc / L)^2 (L / dc - 1 + exp(-L / dc))."""
    if h >= 0.5 * (span_i + span_j):
        return math.exp(-h / dc) * _sinhc(0.5 * span_i / dc) * _sinhc(0.5 * span_j / dc)
    li, lj = max(span_i, 1e-6 * dc), max(span_j, 1e-6 * dc)
    a_i, b_i, a_j, b_j = -0.5 * li, 0.5 * li, h - 0.5 * lj, h + 0.5 * lj
    return (_phi(b_i - a_j, dc) - _phi(a_i - a_j, dc) - _phi(b_i - b_j, dc)
            + _phi(a_i - b_j, dc)) / (li * lj)


@_jit
def _own_variances(spans: FloatArray, index: npt.NDArray[np.int64], dc: float,
                   out: FloatArray) -> None:
    """``out[k]`` = the variance factor :func:`segment_covariance` (0, L, L) of anchor
    ``index[k]``'s span L (1 for a point)."""
    for k in range(len(index)):
        out[k] = segment_covariance(0.0, spans[index[k]], spans[index[k]], dc)


@_jit
def _absorption_m(an: FloatArray, spans: FloatArray, index: npt.NDArray[np.int64],
                  dpsi: FloatArray,
                  jac: FloatArray, a_inv: FloatArray, lag: FloatArray,
                  which: npt.NDArray[np.int64], dc: float, out: FloatArray) -> None:
    """sum over each lag class of (H E + E H^T - H E H^T)_ij at ``dc`` (0 = E = I) into
    ``out``: what the fit takes from the expected correlogram (see
    :func:`correlogram_decorrelation_m`). With Y_j = sum_k d_k E_kj J_k, G_i = A^-1 J_i and
    P = A^-1 (sum_j Y_j d_j J_j^T) A^-1: (H E)_ij = G_i . Y_j, (H E H^T)_ij = J_i^T P J_j."""
    n = len(dpsi)
    y = np.zeros((n, 4))
    for i in range(n):
        y[i] = dpsi[i] * jac[i]
    if dc > 0.0:
        own = np.empty(n)
        _own_variances(spans, index, dc, own)
        apart = np.empty(n)  # apart: exp(-h / dc) apart_i apart_j (segment_covariance)
        for i in range(n):
            apart[i] = _sinhc(0.5 * spans[index[i]] / dc) / math.sqrt(own[i])
        p = 0
        for i in range(n):
            for j in range(i + 1, n):
                if lag[p] < 40.0 * dc:
                    if lag[p] >= 0.5 * (spans[index[i]] + spans[index[j]]):
                        e = math.exp(-lag[p] / dc) * apart[i] * apart[j]
                    else:
                        e = segment_covariance(lag[p], spans[index[i]], spans[index[j]],
                                               dc) / math.sqrt(own[i] * own[j])
                    for c in range(4):
                        y[j, c] += dpsi[i] * e * jac[i, c]
                        y[i, c] += dpsi[j] * e * jac[j, c]
                p += 1
    g = jac @ a_inv
    z = np.zeros((4, 4))
    for j in range(n):
        for r in range(4):
            for c in range(4):
                z[r, c] += y[j, r] * dpsi[j] * jac[j, c]
    pj = jac @ (a_inv @ z @ a_inv).T  # row i: P J_i
    out[:] = 0.0
    for i in range(n):
        out[0] += 2.0 * np.dot(g[i], y[i]) - np.dot(jac[i], pj[i])
    p = 0
    for i in range(n):
        for j in range(i + 1, n):
            q = which[p]
            if q > 0:
                out[q] += (g[i, 0] * y[j, 0] + g[i, 1] * y[j, 1] + g[i, 2] * y[j, 2]
                           + g[i, 3] * y[j, 3] + g[j, 0] * y[i, 0] + g[j, 1] * y[i, 1]
                           + g[j, 2] * y[i, 2] + g[j, 3] * y[i, 3]
                           - jac[i, 0] * pj[j, 0] - jac[i, 1] * pj[j, 1]
                           - jac[i, 2] * pj[j, 2] - jac[i, 3] * pj[j, 3])
            p += 1


@_jit
def _correlogram_misfit(log_dc: float, total: FloatArray, pair_count: FloatArray,
                        sub_count: FloatArray, sub_class: npt.NDArray[np.int64],
                        sub_lag: FloatArray, n: int, span: float, absorbed: FloatArray
                        ) -> float:
    """sum_q (S_q - s^2 T_q)^2 / N_q at dc = exp(``log_dc``), s^2 >= 0 at its best; anchors
    of ``span`` metres (0 = points)."""
    dc = math.exp(log_dc)
    own = segment_covariance(0.0, span, span, dc)
    model = np.zeros(len(total))
    model[0] = float(n)
    for f in range(len(sub_count)):
        if sub_count[f] > 0.0:
            model[sub_class[f]] += sub_count[f] * segment_covariance(sub_lag[f], span, span,
                                                                     dc) / own
    model -= absorbed
    cross = own = 0.0
    for q in range(len(total)):
        if pair_count[q] > 0.0:
            cross += total[q] * model[q] / pair_count[q]
            own += model[q] * model[q] / pair_count[q]
    s2 = max(cross / own, 0.0) if own > 0.0 else 0.0
    misfit = 0.0
    for q in range(len(total)):
        if pair_count[q] > 0.0:
            misfit += (total[q] - s2 * model[q]) ** 2 / pair_count[q]
    return misfit


@_jit
def _best_log_dc(total: FloatArray, pair_count: FloatArray, sub_count: FloatArray,
                 sub_class: npt.NDArray[np.int64], sub_lag: FloatArray, n: int, span: float,
                 absorbed: FloatArray, low: float, high: float) -> float:
    """The log dc in [low, high] of least :func:`_correlogram_misfit`: the best of a grid of
    ``DC_GRID`` points, refined by golden section between its neighbours."""
    step = (high - low) / (DC_GRID - 1)
    best, best_k = math.inf, 0
    for k in range(DC_GRID):
        value = _correlogram_misfit(low + k * step, total, pair_count, sub_count, sub_class,
                                    sub_lag, n, span, absorbed)
        if value < best:
            best, best_k = value, k
    a = low + max(best_k - 1, 0) * step
    b = low + min(best_k + 1, DC_GRID - 1) * step
    ratio = 0.5 * (math.sqrt(5.0) - 1.0)
    c, d = b - ratio * (b - a), a + ratio * (b - a)
    fc = _correlogram_misfit(c, total, pair_count, sub_count, sub_class, sub_lag, n, span,
                             absorbed)
    fd = _correlogram_misfit(d, total, pair_count, sub_count, sub_class, sub_lag, n, span,
                             absorbed)
    for _ in range(GOLDEN_STEPS):
        if fc < fd:
            b, d, fd = d, c, fc
            c = b - ratio * (b - a)
            fc = _correlogram_misfit(c, total, pair_count, sub_count, sub_class, sub_lag, n,
                                     span, absorbed)
        else:
            a, c, fc = c, d, fd
            d = a + ratio * (b - a)
            fd = _correlogram_misfit(d, total, pair_count, sub_count, sub_class, sub_lag, n,
                                     span, absorbed)
    middle = 0.5 * (a + b)
    if best_k == 0 and best <= min(fc, fd):
        return low
    return middle
