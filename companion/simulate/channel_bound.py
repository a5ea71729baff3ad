"""The Monte Carlo's CRLB column in a world that differs from the assumed model: the bound of the
TRUE world with PL0 and the exponent unknown and the shadowing's correlation between anchors
(``bounds.channel_crlb_m``), for every flown prefix of anchors at every target.

An anchor is a measurement: a waypoint's reading, or a bin's dB-mean of readings. The
measurements' covariance is sigma^2 Rbar, Rbar_ij the mean of Gudmundson's correlation
exp(-|p - q| / dc) over the readings p of anchor i and q of anchor j (1 for p = q; dc = 0:
readings independent). So a bin's own variance is sigma^2 times the mean correlation within it:
averaging lowers it only as far as the field decorrelates inside the bin (about 10 % for a 10 m
bin at dc = 30 m; by the number of readings when they are independent), and neighbouring bins
are correlated as their readings are. The Jacobian is eq. (1)'s at the anchor's position (the
model the estimators fit to it); lost readings, the antenna pattern and the receiver's
sensitivity are not in it.

All prefixes at once: with C = L L^T (Cholesky), the rows of W = L^-1 H depend only on the
anchors up to theirs, and the leading n x n block of L is the Cholesky factor of the first n
anchors' covariance, so J_n = H_n^T C_n^-1 H_n = sum_{i<n} w_i w_i^T is a running sum.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt
from scipy.linalg import solve_triangular

from companion.localization.bounds import SINGULAR_RATIO, covariance_bound_m2

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

JITTER = 1e-9
"""Added to the correlation's diagonal before the Cholesky factorisation (rounding only)."""


def anchor_correlation(readings_enu_m: FloatArray, starts: IntArray,
                       decorrelation_m: float) -> FloatArray:
    """Rbar (M, M): the mean correlation between the readings (R, 3) of anchors m and m'
    (anchor m is readings ``starts[m]`` up to the next start; ENU metres), with Gudmundson's
    exp(-d / dc) between readings, or independent readings for ``decorrelation_m`` 0."""
    counts = np.diff(np.append(starts, len(readings_enu_m)))
    if decorrelation_m <= 0:
        return np.diag(1.0 / counts)
    out = np.empty((len(starts), len(starts)))
    for m, (a, n) in enumerate(zip(starts, counts, strict=True)):
        gaps = np.linalg.norm(readings_enu_m[a:a + n, None, :] - readings_enu_m[None], axis=-1)
        per_reading = np.exp(-gaps / decorrelation_m).mean(axis=0)  # (R,)
        out[m] = np.add.reduceat(per_reading, starts) / counts
    return 0.5 * (out + out.T)


def prefix_channel_crlb_m(anchors_enu_m: FloatArray, targets_enu_m: FloatArray, exponent: float,
                          sigma_db: float, correlation: FloatArray) -> FloatArray:
    """sqrt(trace) of the (east, north) block of J_n^-1 for every prefix of n anchors (N, 3)
    at every target (T, 3): (T, N) metres, inf where J_n is singular, 0 without shadowing.

    ``exponent`` is the true one; (east, north, A, n) are unknown with A = Ptx - PL0; the
    measurements' covariance is sigma^2 ``correlation`` (N, N). The Jacobian of the mean RSSI
    mu_i = A - 10 n log10 d_i is bounds.channel_fisher_information's: -(10 n / ln 10) g_i /
    d_i^2 (g_i the horizontal offset from anchor i to the target), 1, -10 log10 d_i. With
    ``correlation`` exp(-|p_i - p_j| / dc) over the anchors it is bounds.channel_crlb_m of each
    prefix.
    """
    n_anchors = len(anchors_enu_m)
    if sigma_db == 0:
        return np.zeros((len(targets_enu_m), n_anchors))
    offsets = targets_enu_m[:, None, :] - anchors_enu_m[None, :, :]  # (T, N, 3)
    d2 = np.maximum(np.einsum("tnd,tnd->tn", offsets, offsets), 1e-12)
    scale = -(10.0 * exponent / math.log(10.0))
    jac = np.stack([scale * offsets[..., 0] / d2, scale * offsets[..., 1] / d2,
                    np.ones(d2.shape), -5.0 * np.log10(d2)], axis=-1)  # (T, N, 4)
    factor = np.linalg.cholesky(sigma_db**2 * (correlation + JITTER * np.eye(n_anchors)))
    flat = jac.transpose(1, 0, 2).reshape(n_anchors, -1)  # (N, T * 4)
    white = solve_triangular(factor, flat, lower=True).reshape(n_anchors, -1, 4)
    info = np.cumsum(np.einsum("nti,ntj->tnij", white, white), axis=1)  # (T, N, 4, 4)
    # the position block of J^-1 is the inverse of the Schur complement of the channel block
    channel = info[..., 2:, 2:]
    ok = np.linalg.cond(channel) < 1.0 / SINGULAR_RATIO
    safe = np.where(ok[..., None, None], channel, np.eye(2))
    cross = info[..., :2, 2:]
    reduced = info[..., :2, :2] - cross @ np.linalg.solve(safe, np.swapaxes(cross, -1, -2))
    reduced = np.where(ok[..., None, None], reduced, 0.0)
    bound = np.sqrt(np.abs(np.trace(covariance_bound_m2(reduced), axis1=-2, axis2=-1)))
    return np.where(np.isnan(bound), np.inf, bound)
