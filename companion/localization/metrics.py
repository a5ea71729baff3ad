"""The paper's performance criteria (Section III-F): RMSE over the flight, long-term RMSE,
its CDF, the required flight distance and the reliability gamma.

Curves are indexed by waypoint (0-based) and paired with the flight distance (metres) flown
from the first waypoint. An RMSE of NaN means "no estimate yet".
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]


def rmse_m(squared_error_sum_m2: npt.ArrayLike, estimates: npt.ArrayLike) -> FloatArray:
    """RMSE over the Monte Carlo trials that have an estimate, sqrt(sum e^2 / count); NaN where
    none has (``estimates`` counts them)."""
    count = np.asarray(estimates, dtype=float)
    value = np.sqrt(np.asarray(squared_error_sum_m2, dtype=float) / np.maximum(count, 1.0))
    return np.where(count > 0, value, np.nan)


def required_flight_distance_m(
    rmse: FloatArray,
    distance_m: FloatArray,
    threshold_m: float,
    localized: npt.ArrayLike | None = None,
) -> float | None:
    """Flight distance after which the RMSE drops below ``threshold_m`` and never again rises to
    or above it (theta; NaN counts as above). ``localized`` (N,) can mark waypoints that do not
    count as below theta whatever the RMSE (some trials had no estimate yet). None when the last
    waypoint is not below theta."""
    below = np.asarray(rmse) < threshold_m  # NaN compares False
    if localized is not None:
        below &= np.asarray(localized, dtype=bool)
    if not below[-1]:
        return None
    above = np.flatnonzero(~below)
    first_held = 0 if above.size == 0 else int(above[-1]) + 1
    return float(distance_m[first_held])


@dataclass(frozen=True)
class Reliability:
    """gamma = 1 / sum_i rho_i with rho_i = 1 when RMSE_i >= RMSE_(i-1) + beta (i = 2..N).

    ``rises`` is the sum. The paper leaves gamma undefined for a curve that never rises; we report
    gamma = 1 there (the paper's best value, as for a single rise) and keep ``rises`` to tell the
    two apart. Pairs with a NaN (no estimate yet) are not counted.
    """

    gamma: float
    rises: int


def reliability(rmse: FloatArray, beta_m: float) -> Reliability:
    """The paper's reliability gamma of an RMSE curve with gap ``beta_m``."""
    r = np.asarray(rmse, dtype=float)
    rises = int(np.sum(r[1:] >= r[:-1] + beta_m))  # NaN compares False
    return Reliability(gamma=1.0 / max(rises, 1), rises=rises)


@dataclass(frozen=True)
class LongTerm:
    """Long-term RMSE: the RMSE at the last waypoint, averaged over targets, with its variance
    across targets (m^2)."""

    mean_m: float
    var_m2: float


def long_term(final_rmse_per_target_m: FloatArray) -> LongTerm:
    """Mean and (population) variance over targets of the RMSE at the last waypoint."""
    v = np.asarray(final_rmse_per_target_m, dtype=float)
    if v.size == 0 or np.isnan(v).any():
        return LongTerm(math.nan, math.nan)
    return LongTerm(float(v.mean()), float(v.var()))


def empirical_cdf(values: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Sorted values and their empirical CDF F(x) = #(v <= x) / n (NaN values dropped)."""
    v = np.sort(np.asarray(values, dtype=float)[~np.isnan(values)])
    return v, np.arange(1, v.size + 1) / max(v.size, 1)
