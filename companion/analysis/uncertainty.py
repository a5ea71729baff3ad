"""Uncertainty ellipses from the CRLB's covariance bound F^-1 (``localization.bounds``).

The ellipse is of the horizontal position (ENU east, north; m^2).
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from companion.localization.bounds import horizontal_covariance_m2

FloatArray = npt.NDArray[np.float64]


def crlb_covariance_m2(anchors_enu_m: FloatArray, target_enu_m: npt.ArrayLike, exponent: float,
                       sigma_db: float) -> FloatArray | None:
    """The 2 x 2 horizontal covariance bound (m^2), None if F is singular or sigma is 0."""
    if sigma_db == 0 or len(anchors_enu_m) == 0:
        return None
    cov = horizontal_covariance_m2(np.asarray(anchors_enu_m, dtype=float), target_enu_m,
                                   exponent, sigma_db)
    return None if np.isnan(cov).any() else cov


def ellipse_axes(covariance_m2: FloatArray, sigmas: float = 2.0) -> tuple[float, float, float]:
    """Width and height (metres, full axes at ``sigmas`` standard deviations) and the angle of
    the width axis (degrees counter-clockwise from east) of a covariance ellipse."""
    values, vectors = np.linalg.eigh(covariance_m2)
    values = np.maximum(values, 0.0)
    angle = math.degrees(math.atan2(vectors[1, 1], vectors[0, 1]))
    return (2 * sigmas * math.sqrt(values[1]), 2 * sigmas * math.sqrt(values[0]), angle)
