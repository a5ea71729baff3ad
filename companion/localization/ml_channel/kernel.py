"""The compiled core of :mod:`companion.localization.ml_channel`: the robust fit of position and
channel, one batch row at a time (its covariance:
:mod:`~companion.localization.ml_channel.sandwich`).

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
LOCAL_SIZE = 14
"""local: cost, half gradient (2), reduced GN Hessian (3), reduced Newton Hessian (3), a, b,
weighted spread of L (ln units), x, y."""

_jit = numba.njit(cache=True, error_model="numpy", nogil=True)


@numba.njit(inline="always")
def schur(m: tuple[float, float, float, float], ak: float, bk: float, al: float,
           bl: float) -> float:
    """[ak, bk] M_tt^-1 [al, bl]^T with M_tt = [[s0, s1], [s1, s2]], ``m`` = (s0, s1, s2,
    1 / det M_tt)."""
    return (m[2] * ak * al - m[1] * (ak * bl + bk * al) + m[0] * bk * bl) * m[3]


@numba.njit(inline="always")
def row_spans(spans: FloatArray, b: int) -> FloatArray:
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
    out[3] = mxx - schur(m, pax, pbx, pax, pbx)
    out[4] = mxy - schur(m, pax, pbx, pay, pby)
    out[5] = myy - schur(m, pay, pby, pay, pby)
    out[6] = mxx + hxx - schur(m, nax, nbx, nax, nbx)
    out[7] = mxy + hxy - schur(m, nax, nbx, nay, nby)
    out[8] = myy + hyy - schur(m, nay, nby, nay, nby)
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



FIT_EAST, FIT_NORTH, FIT_LOG_OFFSET, FIT_EXPONENT_RATIO, FIT_SCALE, FIT_COST, FIT_LOG_SPREAD, \
    FIT_SINGULAR = range(8)
"""The columns of a fit row (B, ``FIT_COLUMNS``) :func:`solve_rows` writes: the position (east,
north, metres), a and b of ln rho = a + b ln d, the robust scale (ln units), the Huber cost at
that scale, the spread of ln d over the anchors, and 1 where the reduced information is
singular (else 0)."""
FIT_COLUMNS = 8
FIT_POSITION = slice(FIT_EAST, FIT_NORTH + 1)
"""The position's columns (east, north) of a fit row, for numpy (not the kernels)."""


@_jit
def solve_rows(anchors: FloatArray, log_range: FloatArray, weight: FloatArray,
               z_t: FloatArray, count: int, starts: FloatArray, scale0: FloatArray,
               active: npt.NDArray[np.bool_], area: FloatArray, out: FloatArray) -> None:
    """The robust fit of every ``active`` row from the likeliest (least-squares cost) of its
    ``starts`` (C, B, 2), NaN = none, into ``out`` (B, ``FIT_COLUMNS``), its columns the
    ``FIT_*`` above."""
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
        out[b, FIT_EAST], out[b, FIT_NORTH] = x, y
        out[b, FIT_LOG_OFFSET], out[b, FIT_EXPONENT_RATIO] = local[9], local[10]
        out[b, FIT_SCALE] = scale
        out[b, FIT_COST] = huber_profile(anchors, b, log_range, usable, z_t[b], x, y, scale,
                                         count, v, trial)
        out[b, FIT_LOG_SPREAD] = local[11]
        out[b, FIT_SINGULAR] = 1.0 if _singular(local) else 0.0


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
