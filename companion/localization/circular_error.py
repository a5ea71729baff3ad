"""The 95 % horizontal error region of an estimate from its 2 x 2 (east, north) covariance.

We state the error as the radius of the circle, centred on the estimate, that holds the given
probability (95 %) of the bivariate normal N(0, C): the R95 of a horizontal position. With
lambda_1 >= lambda_2 the eigenvalues of C (m^2) and k = lambda_2 / lambda_1, the probability
inside radius r = s sqrt(lambda_1) is, integrating over the major-axis coordinate z (in units
of sqrt(lambda_1)) and substituting z = s sin t,

    P(s) = int_{-pi/2}^{pi/2} phi(s sin t) erf(s cos t / sqrt(2 k)) s cos t dt,

which is smooth in t (Gauss-Legendre); it lies between the one-dimensional case (k = 0,
s = sqrt(2) erfinv(p), 1.960 at 95 %) and the circular case (k = 1, s = sqrt(-2 ln(1 - p)),
2.448), which bracket the bisection on s. The ellipse is the density contour holding the same
probability: semi-axes sqrt(lambda_i chi2_2(p)) with chi2_2(p) = -2 ln(1 - p).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from scipy.special import erf, erfinv

FloatArray = npt.NDArray[np.float64]

PROBABILITY = 0.95
"""The probability the stated radius and ellipse hold."""
_NODES, _WEIGHTS = np.polynomial.legendre.leggauss(96)
_T = _NODES * (math.pi / 2)  # t in (-pi/2, pi/2)
_W = _WEIGHTS * (math.pi / 2)
_BISECTIONS = 36


def _probability_inside(s: FloatArray, k: FloatArray) -> FloatArray:
    """P(s) of the module docstring for each (s, k), k in [0, 1]."""
    z = s[..., None] * np.sin(_T)
    c = s[..., None] * np.cos(_T)
    with np.errstate(divide="ignore"):
        arg = np.where(k[..., None] > 0, c / np.sqrt(2.0 * k[..., None]), np.inf)
    phi = np.exp(-0.5 * z * z) / math.sqrt(2.0 * math.pi)
    return np.sum(_W * phi * erf(arg) * c, axis=-1)


def circle_radius_m(covariance_m2: npt.ArrayLike, probability: float = PROBABILITY) -> FloatArray:
    """Radius (metres) of the circle about the estimate holding ``probability`` of N(0, C),
    for covariances (..., 2, 2) in m^2 (east, north); NaN where C is not finite or not
    positive semi-definite. A zero covariance gives 0."""
    cov = np.asarray(covariance_m2, dtype=float)
    out = np.full(cov.shape[:-2], np.nan)
    ok = np.isfinite(cov).all(axis=(-2, -1))
    values = np.zeros((*cov.shape[:-2], 2))
    if ok.any():
        values[ok] = np.linalg.eigvalsh(0.5 * (cov[ok] + np.swapaxes(cov[ok], -1, -2)))
    major, minor = values[..., 1], values[..., 0]
    ok &= minor >= -1e-9 * np.maximum(major, 0.0)
    ok &= major >= 0
    k = np.where(major > 0, np.clip(minor, 0.0, None) / np.where(major > 0, major, 1.0), 1.0)
    lo = np.full(k.shape, math.sqrt(2.0) * float(erfinv(probability)))
    hi = np.full(k.shape, math.sqrt(-2.0 * math.log1p(-probability)))
    for _ in range(_BISECTIONS):
        mid = 0.5 * (lo + hi)
        inside = _probability_inside(mid, k) >= probability
        hi, lo = np.where(inside, mid, hi), np.where(inside, lo, mid)
    radius = 0.5 * (lo + hi) * np.sqrt(np.clip(major, 0.0, None))
    out[ok] = radius[ok]
    return out


@dataclass(frozen=True, kw_only=True)
class Ellipse:
    """The ``probability`` contour of N(0, C): semi-axes in metres, the major axis's compass
    bearing in degrees clockwise from north (0 to 180)."""

    semi_major_m: float
    semi_minor_m: float
    major_bearing_deg: float
    probability: float = PROBABILITY

    def outline_enu_m(self, points: int = 72) -> FloatArray:
        """(points + 1, 2) east, north offsets (metres) around the ellipse, closed."""
        t = np.linspace(0.0, 2.0 * math.pi, points + 1)
        b = math.radians(self.major_bearing_deg)
        major, minor = np.array([math.sin(b), math.cos(b)]), np.array([math.cos(b),
                                                                       -math.sin(b)])
        ring = (self.semi_major_m * np.cos(t)[:, None] * major
                + self.semi_minor_m * np.sin(t)[:, None] * minor)
        ring[-1] = ring[0]
        return ring


def chi2_2_quantile(probability: float = PROBABILITY) -> float:
    """The ``probability`` quantile of chi^2 with 2 degrees of freedom, -2 ln(1 - p) (5.991 at
    95 %): the squared Mahalanobis radius of the ellipse."""
    return -2.0 * math.log1p(-probability)


def inside_ellipse(error_m: npt.ArrayLike, covariance_m2: npt.ArrayLike,
                   probability: float = PROBABILITY) -> npt.NDArray[np.bool_]:
    """True (...) where the (east, north) error (..., 2), metres, lies inside the
    ``probability`` ellipse of its covariance (..., 2, 2), m^2 (the one :func:`ellipse`
    gives); False where the error or the covariance is not finite."""
    error = np.asarray(error_m, dtype=float)
    cov = np.asarray(covariance_m2, dtype=float)
    ok = np.isfinite(cov).all(axis=(-2, -1)) & np.isfinite(error).all(axis=-1)
    inverse = np.linalg.inv(np.where(ok[..., None, None], cov, np.eye(2)))
    e = np.where(ok[..., None], error, 0.0)
    distance = np.einsum("...i,...ij,...j->...", e, inverse, e)
    return np.asarray(ok & (distance <= chi2_2_quantile(probability)))


def ellipse(covariance_m2: npt.ArrayLike, probability: float = PROBABILITY) -> Ellipse | None:
    """The ``probability`` ellipse of one 2 x 2 (east, north) covariance (m^2); None where it
    is not finite or not positive semi-definite."""
    cov = np.asarray(covariance_m2, dtype=float)
    if cov.shape != (2, 2) or not np.isfinite(cov).all():
        return None
    values, vectors = np.linalg.eigh(0.5 * (cov + cov.T))
    if values[0] < -1e-9 * max(float(values[1]), 0.0) or values[1] < 0:
        return None
    scale = chi2_2_quantile(probability)
    east, north = float(vectors[0, 1]), float(vectors[1, 1])
    bearing = math.degrees(math.atan2(east, north)) % 180.0
    return Ellipse(semi_major_m=math.sqrt(scale * max(float(values[1]), 0.0)),
                   semi_minor_m=math.sqrt(scale * max(float(values[0]), 0.0)),
                   major_bearing_deg=bearing, probability=probability)
