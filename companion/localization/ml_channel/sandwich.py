"""ML-CH's predicted error: the sandwich covariance of a robust fit's (x, y, a, b) with the
shadowing's correlation between anchors, and the reduced Huber information of the position
(compiled; :func:`sandwich_rows`). Arrays as in :mod:`~companion.localization.ml_channel.kernel`."""

from __future__ import annotations

import math

import numba
import numpy as np
import numpy.typing as npt

from companion.localization.ml_channel.correlogram import (
    DC_SAFETY_FACTOR,
    correlogram_decorrelation_m,
)
from companion.localization.ml_channel.kernel import (
    FIT_EAST,
    FIT_EXPONENT_RATIO,
    FIT_LOG_OFFSET,
    FIT_NORTH,
    FIT_SCALE,
    HUBER_K,
    row_spans,
    schur,
)
from companion.localization.ml_kernel import MIN_DISTANCE_SQ_M2, _row_anchors
from companion.localization.shadowing_correlation import (
    anchor_correlation,
    distance,
    span_factors,
)

FloatArray = npt.NDArray[np.float64]

_jit = numba.njit(cache=True, error_model="numpy", nogil=True)


@_jit
def sandwich_rows(anchors: FloatArray, spans: FloatArray, log_range: FloatArray,
                  weight: FloatArray,
                  z_t: FloatArray, count: int, fit: FloatArray, decorrelation_m: FloatArray,
                  active: npt.NDArray[np.bool_], cov: FloatArray, info: FloatArray,
                  used_dc: FloatArray, rho_cache: FloatArray, rho_state: FloatArray) -> None:
    """The sandwich covariance A^-1 B A^-1 (B, 4, 4) of (x, y, a, b) of every ``active`` row's
    ``fit`` (B, ``FIT_COLUMNS``: :mod:`.kernel`'s ``FIT_*``), and the reduced Huber
    information ``info`` (B, 2, 2) of the position (1/m^2, the curvature of sum rho(r / s)).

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

    ``rho_cache`` (>= count (count - 1) / 2, or empty: none) keeps R_ij of a one-row problem
    whose anchors are only ever appended, packed by anchor index (pair i < j at j (j - 1) / 2
    + i), for the dc and anchor count in ``rho_state`` (2,): a later call at the same dc
    computes only the new anchors' pairs (O(anchors) exponentials, not O(anchors^2)).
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
        sp = row_spans(spans, row)
        x, y = fit[row, FIT_EAST], fit[row, FIT_NORTH]
        icept, slope = fit[row, FIT_LOG_OFFSET], fit[row, FIT_EXPONENT_RATIO]
        scale = fit[row, FIT_SCALE]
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
            span_factors(sp, index[:n], dc, own, apart)
            caching = rho_cache.shape[0] > 0 and log_range.shape[0] == 1
            known = int(rho_state[1]) if caching and rho_state[0] == dc else 0
            for m in range(n):
                # g = sum over k < m of R_km J_k, then J_m g^T + g J_m^T: 4 products a pair
                j = index[m]
                column = j * (j - 1) // 2
                g0 = g1 = g2 = g3 = 0.0
                for k in range(m):
                    i = index[k]
                    if j < known:
                        rho = rho_cache[column + i]
                    else:
                        h = distance(an[i], an[j])
                        rho = 0.0 if h > 40.0 * dc else anchor_correlation(  # exp(-40): nothing
                            h, sp[i], sp[j], dc, own[k], own[m], apart[k], apart[m])
                        if caching:
                            rho_cache[column + i] = rho
                    g0 += rho * jac[k, 0]
                    g1 += rho * jac[k, 1]
                    g2 += rho * jac[k, 2]
                    g3 += rho * jac[k, 3]
                g = (g0, g1, g2, g3)
                for p in range(4):
                    for q in range(4):
                        b_mat[p, q] += jac[m, p] * g[q] + g[p] * jac[m, q]
            if caching:
                rho_state[0], rho_state[1] = dc, count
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
                info[row, p, q] = (a_mat[p, q] - schur(m4, a_mat[p, 2], a_mat[p, 3], a_mat[q, 2],
                                                        a_mat[q, 3])) / (scale * scale)
