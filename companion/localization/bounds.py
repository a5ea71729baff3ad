"""Cramer-Rao lower bound of RSS localization under log-normal shadowing (Patwari et al. 2003).

With RSSI in dB following eq. (1), rssi_i = P0 - 10 alpha log10(d_i) + n_i, n_i ~ N(0, sigma^2),
the derivative of the mean with respect to the target position is
-(10 alpha / ln 10) g_i / d_i^2, with g_i the offset from anchor i to the target and d_i the 3D
range. The Fisher information about the position is therefore

    F = (10 alpha / (sigma ln 10))^2 * sum_i g_i g_i^T / d_i^4

over the (east, north) components of g_i when the target altitude is known (the default, as the
flat-trajectory solve assumes) or all three components for the 3D bound. When the transmit power
(P0, equivalently PL0) is unknown and estimated jointly, its row of the information matrix
(derivative 1 per anchor) is eliminated by the Schur complement, which can only raise the bound.
The bound on the RMS position error of any unbiased estimator is sqrt(trace(F^-1)), in metres.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]

SINGULAR_RATIO = 1e-12
"""F counts as singular where det(F) < SINGULAR_RATIO * trace(F)^k (k = 2 or 3)."""


def fisher_information(anchors_enu_m: FloatArray, target_enu_m: npt.ArrayLike, exponent: float,
                       sigma_db: float, *, dims: int = 2, unknown_pl0: bool = False,
                       weights: FloatArray | None = None) -> FloatArray:
    """F about the target position (..., dims, dims), 1/m^2, for anchors (..., S, 3) and a target
    (..., 3) broadcast over leading batch axes.

    ``dims`` 2 is (east, north) with the altitude known, 3 adds up. ``weights`` (..., S) of 0 or 1
    leave anchors out (anchors not flown in a batch of varied trajectories). Needs sigma > 0.
    """
    anchors = np.asarray(anchors_enu_m, dtype=float)
    target = np.asarray(target_enu_m, dtype=float)
    offsets = target[..., None, :] - anchors  # (..., S, 3)
    d2 = np.maximum(np.einsum("...sd,...sd->...s", offsets, offsets), 1e-12)
    k = 10.0 * exponent / (sigma_db * math.log(10.0))
    w = np.ones(d2.shape) if weights is None else np.broadcast_to(weights, d2.shape)
    jac = k * offsets[..., :dims] / d2[..., None]  # d(mean rssi)/d(position) / sigma, sign dropped
    fisher = np.swapaxes(w[..., None] * jac, -1, -2) @ jac  # sum_s w_s jac_s jac_s^T
    if unknown_pl0:
        # P0's derivative is 1/sigma per anchor (same sign convention): Schur complement
        cross = np.einsum("...s,...sd->...d", w, jac) / sigma_db
        own = np.maximum(w.sum(axis=-1), 1e-300) / sigma_db**2
        fisher = fisher - cross[..., :, None] * cross[..., None, :] / own[..., None, None]
    return np.asarray(fisher)


def covariance_bound_m2(fisher: FloatArray) -> FloatArray:
    """F^-1 (..., k, k), m^2; NaN where F is singular (too few independent directions)."""
    k = fisher.shape[-1]
    trace = np.trace(fisher, axis1=-2, axis2=-1)
    det = np.linalg.det(fisher)
    ok = np.isfinite(det) & (det > SINGULAR_RATIO * np.maximum(trace, 1e-300) ** k)
    safe = np.where(ok[..., None, None], fisher, np.eye(k))
    return np.where(ok[..., None, None], np.linalg.inv(safe), np.nan)


def horizontal_covariance_m2(anchors_enu_m: FloatArray, target_enu_m: npt.ArrayLike,
                             exponent: float, sigma_db: float) -> FloatArray:
    """The horizontal covariance bound F^-1 (..., 2, 2), m^2, at ``target_enu_m``: zeros
    without shadowing, NaN where F is singular. Its trace's root is :func:`crlb_m`."""
    target = np.asarray(target_enu_m, dtype=float)
    if sigma_db == 0:
        return np.zeros((*target.shape[:-1], 2, 2))
    return covariance_bound_m2(fisher_information(anchors_enu_m, target, exponent, sigma_db))


def crlb_m(anchors_enu_m: FloatArray, target_enu_m: npt.ArrayLike, exponent: float,
           sigma_db: float, *, dims: int = 2, unknown_pl0: bool = False,
           weights: FloatArray | None = None) -> FloatArray:
    """sqrt(trace(F^-1)) (...), metres: inf where F is singular, 0 without shadowing."""
    target = np.asarray(target_enu_m, dtype=float)
    if sigma_db == 0:
        batch = np.broadcast_shapes(target.shape[:-1], np.shape(anchors_enu_m)[:-2])
        return np.zeros(batch)
    cov = covariance_bound_m2(fisher_information(anchors_enu_m, target, exponent, sigma_db,
                                                 dims=dims, unknown_pl0=unknown_pl0,
                                                 weights=weights))
    bound = np.sqrt(np.abs(np.trace(cov, axis1=-2, axis2=-1)))
    return np.where(np.isnan(bound), np.inf, bound)


def horizontal_crlb_m(anchors_enu_m: FloatArray, target_enu_m: npt.ArrayLike, exponent: float,
                      sigma_db: float) -> float:
    """The horizontal bound (altitude, PL0 known), anchors (S, 3), a target (3,); metres."""
    return float(crlb_m(anchors_enu_m, target_enu_m, exponent, sigma_db))


def prefix_crlb_m(anchors_enu_m: FloatArray, targets_enu_m: FloatArray, exponent: float,
                  sigma_db: float) -> FloatArray:
    """The horizontal CRLB of every flown prefix {1..n} at every target: (T, N) metres.

    The Fisher information of a prefix is a running sum over anchors, so all prefixes cost one
    cumulative sum; inf where the prefix is degenerate (fewer than two independent directions).
    """
    if sigma_db == 0:
        return np.zeros((len(targets_enu_m), len(anchors_enu_m)))
    offsets = targets_enu_m[:, None, :] - anchors_enu_m[None, :, :]  # (T, N, 3)
    d4 = np.maximum(np.einsum("tnd,tnd->tn", offsets, offsets), 1e-12) ** 2
    scale = (10.0 * exponent / (sigma_db * math.log(10.0))) ** 2
    gx, gy = offsets[..., 0], offsets[..., 1]
    a = scale * np.cumsum(gx * gx / d4, axis=1)
    b = scale * np.cumsum(gx * gy / d4, axis=1)
    c = scale * np.cumsum(gy * gy / d4, axis=1)
    det = a * c - b * b
    ok = det > SINGULAR_RATIO * np.maximum(a + c, 1e-300) ** 2
    # trace of the 2x2 inverse: (a + c) / det
    return np.where(ok, np.sqrt(np.abs(a + c) / np.where(ok, det, 1.0)), np.inf)


def channel_fisher_information(anchors_enu_m: FloatArray, target_enu_m: npt.ArrayLike,
                               exponent: float, sigma_db: float, decorrelation_m: float = 0.0,
                               *, unknown_pl0: bool = True,
                               unknown_exponent: bool = True) -> FloatArray:
    """J = H^T C^-1 H (..., k, k) about (east, north[, A][, n]) from anchors (S, 3) or
    (..., S, 3) at targets (..., 3), the target altitude known.

    H is the Jacobian of the mean RSSI (dB) of eq. (1), mu_i = A - 10 n log10 d_i, w.r.t.
    (east, north, A, n): -(10 n / ln 10) g_i / d_i^2 (g_i the horizontal offset from anchor i
    to the target), 1, -10 log10 d_i; C = sigma^2 exp(-|p_i - p_j| / dc) the shadowing
    covariance with Gudmundson's correlation between anchors p_i, p_j (dc = 0: sigma^2 I). The
    Gaussian Fisher information with a known covariance (Kay, Fundamentals of Statistical
    Signal Processing I, eq. 3.31, the mean term) is this J. Units: 1/m^2, 1/(m dB), ...
    """
    anchors = np.asarray(anchors_enu_m, dtype=float)
    target = np.asarray(target_enu_m, dtype=float)
    offsets = target[..., None, :] - anchors  # (..., S, 3)
    d2 = np.maximum(np.einsum("...sd,...sd->...s", offsets, offsets), 1e-12)
    columns = [-(10.0 * exponent / math.log(10.0)) * offsets[..., k] / d2 for k in range(2)]
    if unknown_pl0:
        columns.append(np.ones(d2.shape))
    if unknown_exponent:
        columns.append(-5.0 * np.log10(d2))
    jac = np.stack(columns, axis=-1)  # (..., S, k)
    if decorrelation_m > 0:
        gaps = np.linalg.norm(anchors[..., :, None, :] - anchors[..., None, :, :], axis=-1)
        cov = sigma_db**2 * np.exp(-gaps / decorrelation_m)
        whitened = np.linalg.solve(cov, jac)  # C^-1 H
    else:
        whitened = jac / sigma_db**2
    return np.asarray(np.swapaxes(jac, -1, -2) @ whitened)


def channel_crlb_m(anchors_enu_m: FloatArray, target_enu_m: npt.ArrayLike, exponent: float,
                   sigma_db: float, decorrelation_m: float = 0.0, *, unknown_pl0: bool = True,
                   unknown_exponent: bool = True) -> FloatArray:
    """sqrt(trace) of the (east, north) block of J^-1 (...), metres
    (:func:`channel_fisher_information`; ``exponent`` the true one): the bound with PL0 and the
    exponent unknown and correlated shadowing. inf where J is singular, 0 without shadowing.
    With both known and dc = 0 it is :func:`crlb_m`; with PL0 alone unknown, ``crlb_m``'s
    ``unknown_pl0``. Correlated readings carry less information than as many independent ones:
    anchors much closer than dc add little (their C^-1 weight is shared)."""
    target = np.asarray(target_enu_m, dtype=float)
    if sigma_db == 0:
        return np.zeros(np.broadcast_shapes(target.shape[:-1], np.shape(anchors_enu_m)[:-2]))
    info = channel_fisher_information(anchors_enu_m, target, exponent, sigma_db,
                                      decorrelation_m, unknown_pl0=unknown_pl0,
                                      unknown_exponent=unknown_exponent)
    if info.shape[-1] > 2:
        # the position block of J^-1 is the inverse of the Schur complement of the channel block
        channel = info[..., 2:, 2:]
        ok = np.linalg.cond(channel) < 1.0 / SINGULAR_RATIO
        safe = np.where(ok[..., None, None], channel, np.eye(channel.shape[-1]))
        cross = info[..., :2, 2:]
        reduced = info[..., :2, :2] - cross @ np.linalg.solve(safe, np.swapaxes(cross, -1, -2))
        info = np.where(ok[..., None, None], reduced, 0.0)
    else:
        info = info[..., :2, :2]
    bound = np.sqrt(np.abs(np.trace(covariance_bound_m2(info), axis1=-2, axis2=-1)))
    return np.where(np.isnan(bound), np.inf, bound)
