"""ML-CH's estimate of the shadowing's decorrelation distance dc (metres) from a fit's robust
scores: the correlogram over pairwise anchor distance, the fit's absorption of the shadowing
accounted for (compiled; :func:`correlogram_decorrelation_m`)."""

from __future__ import annotations

import math

import numba
import numpy as np
import numpy.typing as npt

from companion.localization.shadowing_correlation import (
    anchor_correlation,
    distance,
    segment_covariance,
    span_factors,
)

FloatArray = npt.NDArray[np.float64]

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
Fitted on benchmarks/studies/channel_unknown.py seed 1 (40 trials x 25 targets, six worlds: 1.5
gives 0.930-0.963) and checked on held-out seeds and targets (docs/localization.md)."""
GOLDEN_STEPS = 20
"""Golden-section steps refining log dc (the bracket shrinks 0.618^20 ~ 7e-5 of a grid step)."""

_jit = numba.njit(cache=True, error_model="numpy", nogil=True)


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
        gaps[k] = distance(an[index[k]], an[index[k + 1]])
    width = np.median(gaps)
    pairs = n * (n - 1) // 2
    lag = np.empty(pairs)
    longest = 0.0
    p = 0
    for i in range(n):
        for j in range(i + 1, n):
            lag[p] = distance(an[index[i]], an[index[j]])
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
        apart = np.empty(n)
        span_factors(spans, index, dc, own, apart)
        p = 0
        for i in range(n):
            for j in range(i + 1, n):
                if lag[p] < 40.0 * dc:
                    e = anchor_correlation(lag[p], spans[index[i]], spans[index[j]], dc,
                                           own[i], own[j], apart[i], apart[j])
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
