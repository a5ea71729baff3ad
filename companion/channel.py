"""Radio channel model of the paper, eq. (1): log-distance path loss with log-normal shadowing.

All powers are in dBm, losses and shadowing in dB, distances in metres, frequencies in hertz.
Randomness comes only from a caller-supplied, seeded :class:`numpy.random.Generator`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

SPEED_OF_LIGHT_M_S = 299_792_458.0
THERMAL_NOISE_DBM_PER_HZ = -174.0

FloatArray = npt.NDArray[np.float64]


def free_space_path_loss_db(distance_m: float, frequency_hz: float) -> float:
    """Free-space path loss 20 log10(4 pi d f / c) in dB (2.4 GHz at 1 m: 40.05 dB)."""
    if distance_m <= 0 or frequency_hz <= 0:
        raise ValueError("distance_m and frequency_hz must be > 0")
    return 20.0 * math.log10(4.0 * math.pi * distance_m * frequency_hz / SPEED_OF_LIGHT_M_S)


def noise_floor_dbm(bandwidth_hz: float, noise_figure_db: float) -> float:
    """Thermal noise floor of a receiver: -174 dBm/Hz + 10 log10(B) + NF, in dBm."""
    return THERMAL_NOISE_DBM_PER_HZ + 10.0 * math.log10(bandwidth_hz) + noise_figure_db


@dataclass(frozen=True, kw_only=True)
class PathLossModel:
    """Eq. (1): PL(d) = PL0 + 10 alpha log10(d / d0) + X_sigma, and RSSI = Ptx - PL(d).

    ``tx_power_dbm`` is the transmitter's EIRP and ``pl0_db`` the loss at ``d0_m``; readings below
    ``noise_floor_dbm`` are not produced (a receiver cannot see them). This is the model the
    estimators assume; the simulated world that readings come from is
    :class:`companion.world.SimulatedWorld`, which uses this eq. (1) with its own parameters.
    """

    tx_power_dbm: float
    pl0_db: float
    d0_m: float = 1.0
    exponent: float = 2.0
    shadowing_sigma_db: float = 0.0
    noise_floor_dbm: float = -math.inf

    def mean_rssi_dbm(self, distance_m: npt.ArrayLike) -> FloatArray:
        """Expected RSSI at ``distance_m`` without shadowing (eq. 1 with X_sigma = 0), dBm."""
        d = np.maximum(np.asarray(distance_m, dtype=float), 1e-9)
        return self.tx_power_dbm - (self.pl0_db + 10.0 * self.exponent * np.log10(d / self.d0_m))

    def sample_rssi_dbm(self, distance_m: npt.ArrayLike, rng: np.random.Generator) -> FloatArray:
        """One shadowed RSSI draw per distance (eq. 1), dBm; NaN where below the noise floor."""
        mean = self.mean_rssi_dbm(distance_m)
        return self.detect(mean - rng.normal(0.0, self.shadowing_sigma_db, size=mean.shape))

    def detect(self, rssi_dbm: npt.ArrayLike) -> FloatArray:
        """What the receiver reports of a received power, dBm: NaN below the noise floor."""
        rssi = np.asarray(rssi_dbm, dtype=float)
        return np.where(rssi >= self.noise_floor_dbm, rssi, np.nan)

    def distance_m(self, rssi_dbm: npt.ArrayLike) -> FloatArray:
        """Invert eq. (1) without shadowing: d = d0 10^((Ptx - RSSI - PL0) / (10 alpha)), metres.

        NaN readings (nothing received) stay NaN.
        """
        loss_db = self.tx_power_dbm - np.asarray(rssi_dbm, dtype=float)
        return self.d0_m * 10.0 ** ((loss_db - self.pl0_db) / (10.0 * self.exponent))
