"""ML-CH's 95 % region where the likelihood is not quadratic: the sandwich covariance's ellipse
grown along rays to where the profile likelihood says the region reaches (compiled;
:func:`grow_rows`). Arrays as in :mod:`~companion.localization.ml_channel.kernel`.

The sandwich A^-1 B A^-1 is the covariance of a fit whose cost is quadratic in the position
over the region; its ellipse is taken with the Jacobian at the estimate. Early in a flight
(the anchors a strip, the emitter beyond it, the estimate pulled towards the anchors) the cost
is far flatter away from the anchors than its curvature at the estimate says, and the
ellipse at the estimate misses the truth (docs/realistic.md, section 2).

The check, along each of ``RAYS`` rays from the estimate x^ to the sandwich's 95 % ellipse
(points x^ + t L c_k, L L^T = 5.991 V, c_k evenly spaced unit vectors, t = 1 on the
ellipse): D(t) = [Q(t) - Q(0)] / s^2, Q the fit's own reweighted least-squares cost (its
final Huber weights held, (a, b) profiled, s the robust scale), is quadratic in t when the
cost is, D(t) = t^2 D'' with D'' = D(``PROBE``) / ``PROBE``^2 read near the estimate. The ray
is grown to the t where D(t) reaches D'' (the value the cost's own curvature gives the
ellipse: the sandwich's calibration kept ray by ray), at most to the survey's edge (the
estimate is constrained to it) and ``2 ** EXPANSIONS``; a ray where D(1) >= D'' keeps t = 1.
The region reported is the smallest ellipse centred at the estimate holding the rays' points
(Khachiyan's algorithm in the frame where the sandwich's ellipse is the unit circle): the
sandwich's own where no ray grew, which is a quadratic cost. Cost: O(anchors) per cost
evaluation, ``RAYS`` x (2 + up to ``EXPANSIONS`` + ``BISECTIONS``) evaluations a row.
"""

from __future__ import annotations

import math

import numba
import numpy as np
import numpy.typing as npt

from companion.localization.ml_channel.kernel import (
    FIT_EAST,
    FIT_EXPONENT_RATIO,
    FIT_LOG_OFFSET,
    FIT_NORTH,
    FIT_SCALE,
    _huber_weights,
    _ln_distance,
)
from companion.localization.ml_kernel import _row_anchors

FloatArray = npt.NDArray[np.float64]

CHI2_2_95 = 5.991
"""The 95 % point of chi^2 with 2 degrees of freedom: the sandwich's 95 % ellipse."""
RAYS = 12
"""Rays from the estimate, evenly spaced in the frame of the sandwich's ellipse."""
PROBE = 0.25
"""Where on a ray (a fraction of the way to the ellipse) the cost's curvature is read."""
EXPANSIONS = 8
"""Doublings of a ray that has not reached its bound: at most 2^8 the sandwich's radius."""
BISECTIONS = 8
"""Halvings of the bracket of a grown ray's end (to 1/256 of the bracket); the outer end kept."""
KHACHIYAN_TOLERANCE = 1e-7
KHACHIYAN_STEPS = 500

_jit = numba.njit(cache=True, error_model="numpy", nogil=True)


@_jit
def grow_rows(anchors: FloatArray, log_range: FloatArray, weight: FloatArray,
              z_t: FloatArray, count: int, fit: FloatArray, active: npt.NDArray[np.bool_],
              bounded: npt.NDArray[np.bool_], area: FloatArray, cov: FloatArray) -> None:
    """Grow every ``active`` row's 2 x 2 covariance ``cov`` (B, 2, 2), metres^2, in place, at
    its fit ``fit`` (B, ``FIT_COLUMNS``: :mod:`.kernel`'s ``FIT_*``) (see the module
    docstring); rays of the rows ``bounded`` stop at the ``area`` (corner e, n, along e, n,
    width, height; empty: none)."""
    size = log_range.shape[1]
    v = np.empty(size)
    reach = np.empty(RAYS)
    for b in range(log_range.shape[0]):
        if not active[b]:
            continue
        c00, c01, c11 = cov[b, 0, 0], cov[b, 0, 1], cov[b, 1, 1]
        if not (c00 > 0.0 and c00 * c11 - c01 * c01 > 0.0):
            continue
        x, y, scale = fit[b, FIT_EAST], fit[b, FIT_NORTH], fit[b, FIT_SCALE]
        _huber_weights(anchors, b, log_range, weight[b], z_t[b], x, y, fit[b, FIT_LOG_OFFSET],
                       fit[b, FIT_EXPONENT_RATIO], scale, count, v)
        s0 = t0 = tyy = 0.0
        for i in range(count):
            s0 += v[i]
            t0 += v[i] * log_range[b, i]
            tyy += v[i] * log_range[b, i] * log_range[b, i]
        sums = np.array([s0, t0, tyy - t0 * t0 / s0])
        base = _profile_cost(anchors, b, log_range, v, z_t[b], count, x, y, sums)
        # L = sqrt(5.991) chol(V): the ellipse is L applied to the unit circle
        l00 = math.sqrt(CHI2_2_95 * c00)
        l10 = CHI2_2_95 * c01 / l00
        l11 = math.sqrt(CHI2_2_95 * (c11 - c01 * c01 / c00))
        norm = scale * scale
        grew = False
        for k in range(RAYS):
            angle = 2.0 * math.pi * k / RAYS
            ca, sa = math.cos(angle), math.sin(angle)
            rx, ry = l00 * ca, l10 * ca + l11 * sa
            cap = _area_reach(area, x, y, rx, ry) if bounded[b] else math.inf
            reach[k] = _ray_reach(anchors, b, log_range, v, z_t[b], count, x, y, rx, ry, cap,
                                  base, norm, sums)
            grew |= reach[k] > 1.0
        if grew:
            _enclose(reach, l00, l10, l11, cov[b])


@_jit
def _profile_cost(anchors: FloatArray, b: int, log_range: FloatArray, v: FloatArray,
                  z_t: float, count: int, x: float, y: float, sums: FloatArray) -> float:
    """Q at (x, y): sum_i v_i (y_i - a - b L_i)^2 with (a, b) the weighted regression of y on
    [1, L], L_i = ln d_i(x, y); ``sums`` = (sum v, sum v y, sum v (y - ybar)^2), which do not
    depend on the position: one pass over the anchors."""
    an = _row_anchors(anchors, b)
    s1 = s2 = t1 = 0.0
    for i in range(count):
        if v[i] == 0.0:
            continue
        ln_d = _ln_distance(an, i, x, y, z_t)
        s1 += v[i] * ln_d
        s2 += v[i] * ln_d * ln_d
        t1 += v[i] * log_range[b, i] * ln_d
    s0, t0 = sums[0], sums[1]
    sxx = s2 - s1 * s1 / s0
    cross = t1 - s1 * t0 / s0
    return sums[2] - (cross * cross / sxx if sxx > 1e-300 else 0.0)


@_jit
def _ray_cost(anchors: FloatArray, b: int, log_range: FloatArray, v: FloatArray, z_t: float,
              count: int, x: float, y: float, rx: float, ry: float, t: float, base: float,
              norm: float, sums: FloatArray) -> float:
    """D(t) = [Q(x^ + t r) - Q(x^)] / s^2 along the ray r = (rx, ry)."""
    return (_profile_cost(anchors, b, log_range, v, z_t, count, x + t * rx, y + t * ry, sums)
            - base) / norm


@_jit
def _ray_reach(anchors: FloatArray, b: int, log_range: FloatArray, v: FloatArray,
               z_t: float, count: int, x: float, y: float, rx: float, ry: float, cap: float,
               base: float, norm: float, sums: FloatArray) -> float:
    """t >= 1 where D(t) reaches D(PROBE) / PROBE^2 (the ray's end), at most ``cap``."""
    target = _ray_cost(anchors, b, log_range, v, z_t, count, x, y, rx, ry, PROBE, base, norm,
                       sums) / (PROBE * PROBE)
    if cap <= 1.0 or _ray_cost(anchors, b, log_range, v, z_t, count, x, y, rx, ry, 1.0, base,
                               norm, sums) >= target:
        return 1.0
    low, high = 1.0, 1.0
    bracketed = False
    for _ in range(EXPANSIONS):
        high = min(2.0 * high, cap)
        if _ray_cost(anchors, b, log_range, v, z_t, count, x, y, rx, ry, high, base, norm,
                     sums) >= target:
            bracketed = True
            break
        low = high
        if high >= cap:
            break
    if not bracketed:
        return high
    for _ in range(BISECTIONS):
        middle = 0.5 * (low + high)
        if _ray_cost(anchors, b, log_range, v, z_t, count, x, y, rx, ry, middle, base, norm,
                     sums) >= target:
            high = middle
        else:
            low = middle
    return high


@_jit
def _area_reach(area: FloatArray, x: float, y: float, rx: float, ry: float) -> float:
    """The largest t with (x, y) + t (rx, ry) in the area (inf without one)."""
    if area.shape[0] == 0:
        return math.inf
    px, py = x - area[0], y - area[1]
    ce, sn = area[2], area[3]
    u, du = px * ce + py * sn, rx * ce + ry * sn
    w, dw = -px * sn + py * ce, -rx * sn + ry * ce
    return max(min(_axis_reach(u, du, area[4]), _axis_reach(w, dw, area[5])), 0.0)


@numba.njit(inline="always")
def _axis_reach(position: float, step: float, length: float) -> float:
    """The largest t with position + t step in [0, length] (inf for a zero step)."""
    if step > 0.0:
        return (length - position) / step
    if step < 0.0:
        return -position / step
    return math.inf


@_jit
def _enclose(reach: FloatArray, l00: float, l10: float, l11: float, out: FloatArray) -> None:
    """The covariance (2, 2) whose 95 % ellipse is the smallest one centred at the estimate
    holding the points reach_k c_k of the unit frame (mapped by L), into ``out``."""
    k_rays = len(reach)
    px, py = np.empty(k_rays), np.empty(k_rays)
    for k in range(k_rays):
        angle = 2.0 * math.pi * k / k_rays
        px[k], py[k] = reach[k] * math.cos(angle), reach[k] * math.sin(angle)
    w = np.full(k_rays, 1.0 / k_rays)
    m00 = m01 = m11 = 0.0
    for _ in range(KHACHIYAN_STEPS):
        m00 = m01 = m11 = 0.0
        for k in range(k_rays):
            m00 += w[k] * px[k] * px[k]
            m01 += w[k] * px[k] * py[k]
            m11 += w[k] * py[k] * py[k]
        det = m00 * m11 - m01 * m01
        best, j = -1.0, 0
        for k in range(k_rays):
            g = (m11 * px[k] * px[k] - 2.0 * m01 * px[k] * py[k] + m00 * py[k] * py[k]) / det
            if g > best:
                best, j = g, k
        step = (best - 2.0) / (2.0 * (best - 1.0))
        if step < KHACHIYAN_TOLERANCE:
            break
        for k in range(k_rays):
            w[k] *= 1.0 - step
        w[j] += step
    # the ellipse {p: p^T M^-1 p <= 2}, grown to hold every point exactly
    det = m00 * m11 - m01 * m01
    worst = 2.0
    for k in range(k_rays):
        worst = max(worst, (m11 * px[k] * px[k] - 2.0 * m01 * px[k] * py[k]
                            + m00 * py[k] * py[k]) / det)
    s00, s01, s11 = worst * m00, worst * m01, worst * m11  # the unit frame's ellipse matrix
    # between the rays the ellipse may dip inside the unit circle (the sandwich's own ellipse):
    # its one eigenvalue below 1 is raised to 1, so the region holds the sandwich's ellipse
    half = 0.5 * (s00 - s11)
    smallest = 0.5 * (s00 + s11) - math.sqrt(half * half + s01 * s01)
    if smallest < 1.0:
        if abs(s01) > 1e-12 * (s00 + s11):
            ex, ey = s01, smallest - s00
        else:
            ex, ey = (1.0, 0.0) if s00 <= s11 else (0.0, 1.0)
        lift = (1.0 - smallest) / (ex * ex + ey * ey)
        s00, s01, s11 = s00 + lift * ex * ex, s01 + lift * ex * ey, s11 + lift * ey * ey
    # back to ENU: covariance = L S L^T / 5.991
    a00 = l00 * s00
    a10, a11 = l10 * s00 + l11 * s01, l10 * s01 + l11 * s11
    out[0, 0] = a00 * l00 / CHI2_2_95
    out[0, 1] = out[1, 0] = a10 * l00 / CHI2_2_95
    out[1, 1] = (a10 * l10 + a11 * l11) / CHI2_2_95
