"""Cramer-Rao lower bound of RSS localization under log-normal shadowing (Patwari et al. 2003).

With RSSI in dB following eq. (1), the Fisher information about the horizontal target position
(target altitude known) from anchors i is

    F = (10 alpha / (sigma ln 10))^2 * sum_i g_i g_i^T / d_i^4

with g_i the horizontal offset from anchor i to the target and d_i the 3D range. The bound on
the RMS horizontal error of any unbiased estimator is sqrt(trace(F^-1)), in metres.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]


def horizontal_crlb_m(anchors_enu_m: FloatArray, target_enu_m: npt.ArrayLike, exponent: float,
                      sigma_db: float) -> float:
    """sqrt(trace(F^-1)) for anchors (S, 3) and a target (3,), metres; inf if F is singular,
    0 without shadowing."""
    if sigma_db == 0:
        return 0.0
    offsets = np.asarray(target_enu_m, dtype=float) - anchors_enu_m
    d2 = np.maximum(np.einsum("sd,sd->s", offsets, offsets), 1e-12)
    g = offsets[:, :2]
    scale = (10.0 * exponent / (sigma_db * math.log(10.0))) ** 2
    fisher = scale * np.einsum("s,sd,se->de", 1.0 / d2**2, g, g)
    det = float(np.linalg.det(fisher))
    if not math.isfinite(det) or det <= 1e-300 * max(float(np.trace(fisher)), 1e-300) ** 2:
        return math.inf
    return math.sqrt(float(np.trace(np.linalg.inv(fisher))))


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
    ok = det > 1e-12 * np.maximum(a + c, 1e-300) ** 2
    # trace of the 2x2 inverse: (a + c) / det
    return np.where(ok, np.sqrt(np.abs(a + c) / np.where(ok, det, 1.0)), np.inf)
