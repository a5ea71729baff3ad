"""The drawn ellipse of a horizontal (ENU east, north; m^2) covariance."""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]


def ellipse_axes(covariance_m2: FloatArray, sigmas: float = 2.0) -> tuple[float, float, float]:
    """Width and height (metres, full axes at ``sigmas`` standard deviations) and the angle of
    the width axis (degrees counter-clockwise from east) of a covariance ellipse."""
    values, vectors = np.linalg.eigh(covariance_m2)
    values = np.maximum(values, 0.0)
    angle = math.degrees(math.atan2(vectors[1, 1], vectors[0, 1]))
    return (2 * sigmas * math.sqrt(values[1]), 2 * sigmas * math.sqrt(values[0]), angle)
