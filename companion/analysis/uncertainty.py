"""Uncertainty ellipses from the CRLB (Patwari et al. 2003), as ``bounds.horizontal_crlb_m``.

The covariance bound of the horizontal position (ENU east, north; m^2) is the inverse Fisher
information ``F^-1`` with ``F = (10 alpha / (sigma ln 10))^2 sum_i g_i g_i^T / d_i^4``; the scalar
bound of ``bounds.horizontal_crlb_m`` is ``sqrt(trace(F^-1))``.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]


def crlb_covariance_m2(anchors_enu_m: FloatArray, target_enu_m: npt.ArrayLike, exponent: float,
                       sigma_db: float) -> FloatArray | None:
    """The 2 x 2 horizontal covariance bound (m^2), None if F is singular or sigma is 0."""
    if sigma_db == 0 or len(anchors_enu_m) == 0:
        return None
    offsets = np.asarray(target_enu_m, dtype=float) - np.asarray(anchors_enu_m, dtype=float)
    d2 = np.maximum(np.einsum("sd,sd->s", offsets, offsets), 1e-12)
    g = offsets[:, :2]
    scale = (10.0 * exponent / (sigma_db * math.log(10.0))) ** 2
    fisher = scale * np.einsum("s,sd,se->de", 1.0 / d2**2, g, g)  # F = k sum g g^T / d^4
    if np.linalg.cond(fisher) > 1e12:
        return None
    return np.asarray(np.linalg.inv(fisher), dtype=float)


def ellipse_axes(covariance_m2: FloatArray, sigmas: float = 2.0) -> tuple[float, float, float]:
    """Width and height (metres, full axes at ``sigmas`` standard deviations) and the angle of
    the width axis (degrees counter-clockwise from east) of a covariance ellipse."""
    values, vectors = np.linalg.eigh(covariance_m2)
    values = np.maximum(values, 0.0)
    angle = math.degrees(math.atan2(vectors[1, 1], vectors[0, 1]))
    return (2 * sigmas * math.sqrt(values[1]), 2 * sigmas * math.sqrt(values[0]), angle)
