"""Fit the log-distance path-loss model (eq. 1) to a flight's RSSI readings.

``RSSI = Ptx - PL0 - 10 alpha log10(d / d0) + X_sigma`` is linear in (PL0, alpha): ordinary
least squares on ``RSSI - Ptx = -PL0 - alpha * 10 log10(d / d0)`` gives PL0 (dB) and the exponent
alpha; sigma (dB) is the residual standard deviation with two degrees of freedom removed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt


@dataclass(frozen=True, kw_only=True)
class PathLossFit:
    """Fitted eq. (1): ``pl0_db`` at ``d0_m`` (metres), ``exponent``, shadowing ``sigma_db``, over
    ``count`` readings."""

    pl0_db: float
    exponent: float
    sigma_db: float
    d0_m: float
    tx_power_dbm: float
    count: int

    def rssi_dbm(self, distance_m: npt.ArrayLike) -> npt.NDArray[np.float64]:
        """The fitted median RSSI (dBm) at ``distance_m`` (metres)."""
        d = np.asarray(distance_m, dtype=float)
        return self.tx_power_dbm - self.pl0_db - 10 * self.exponent * np.log10(d / self.d0_m)


def fit_path_loss(distance_m: npt.ArrayLike, rssi_dbm: npt.ArrayLike, tx_power_dbm: float,
                  d0_m: float = 1.0) -> PathLossFit | None:
    """Least-squares fit of eq. (1); None with fewer than three usable readings or a single
    distance (readings at d <= 0 or non-finite are dropped)."""
    d = np.asarray(distance_m, dtype=float)
    r = np.asarray(rssi_dbm, dtype=float)
    keep = np.isfinite(d) & np.isfinite(r) & (d > 0)
    d, r = d[keep], r[keep]
    if d.size < 3 or np.ptp(np.log10(d)) == 0:
        return None
    x = 10 * np.log10(d / d0_m)
    a = np.column_stack([np.ones_like(x), x])  # RSSI - Ptx = -PL0 * 1 - alpha * x
    (c0, c1), *_ = np.linalg.lstsq(a, r - tx_power_dbm, rcond=None)
    residual = r - tx_power_dbm - (c0 + c1 * x)
    sigma = math.sqrt(float(residual @ residual) / max(d.size - 2, 1))
    return PathLossFit(pl0_db=float(-c0), exponent=float(-c1), sigma_db=sigma, d0_m=d0_m,
                       tx_power_dbm=tx_power_dbm, count=int(d.size))
