"""A realistic readings CSV for tests and benchmarks: what a receiver logging at 30 Hz on a
lawnmower survey writes, with the channel's parameters known.

The vehicle sits on the ground at the survey's south-west corner, climbs vertically to the
survey altitude, flies the parallel tracks (east-west legs) at constant ground speed (and, on
request, descends at the last corner and sits there: ``land_s``) and logs
``time, lat, lon, alt, rssi_db, quality`` at ``rate_hz``; the logged positions may carry GPS
noise, independent per sample (``gps_noise_m`` on east and north, ``alt_noise_m`` on the
altitude: 1 sigma, metres), the RSSI does not.
The RSSI (uncalibrated dB: dBm plus an unknown receiver offset, folded into ``a_db``) follows
eq. (1),

    RSSI_k = A - 10 n log10(d_k) + X_k,

with Gudmundson's shadowing: X is exponentially correlated along the path with decorrelation
distance dc, i.e. AR(1) per sample, X_k = rho_k X_(k-1) + sqrt(1 - rho_k^2) sigma e_k with
rho_k = exp(-step_k / dc) (step_k the metres travelled since the previous sample). A share of
readings is lost (empty cell); a share of the flight, in stretches, is below detection quality
(quality < 0.5): there the RSSI is not the emitter's (uniform junk over the readings' span).
ENU metres are about the takeoff point (the track's south-west corner), up above takeoff.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt

from companion.geo import GeoOrigin, enu_to_wgs84

FloatArray = npt.NDArray[np.float64]

LOW_QUALITY = 0.5
"""Readings with quality below this are junk (the gate to use: ``--min-quality 0.5``)."""


@dataclass(frozen=True, kw_only=True)
class SyntheticFlight:
    """What :func:`write_flight_csv` wrote: the truth (ENU metres about takeoff, up above it),
    the rows written, the lost readings, the rows below ``LOW_QUALITY``, the rows written
    standing on the ground (before the climb, after the descent) and the horizontal length of
    the path flown (metres)."""

    path: Path
    target_enu_m: tuple[float, float, float]
    a_db: float
    exponent: float
    sigma_db: float
    decorrelation_m: float
    rows: int
    lost: int
    low_quality: int
    standing: int
    horizontal_m: float


def lawnmower_path_enu_m(width_m: float, height_m: float, spacing_m: float,
                         altitude_m: float, speed_m_s: float, rate_hz: float,
                         ground_s: float = 3.0, climb_m_s: float = 2.0,
                         land_s: float = 0.0) -> FloatArray:
    """Positions (N, 3) sampled at ``rate_hz``: ``ground_s`` on the ground at (0, 0), the
    vertical climb, then east-west legs ``spacing_m`` apart from south to north; with
    ``land_s`` > 0 the vertical descent at the last corner and ``land_s`` on the ground."""
    legs = math.floor(height_m / spacing_m + 1e-9) + 1
    corners = [(0.0, 0.0, 0.0), (0.0, 0.0, altitude_m)]
    for k in range(legs):
        y = k * spacing_m
        xs = (0.0, width_m) if k % 2 == 0 else (width_m, 0.0)
        corners += [(xs[0], y, altitude_m), (xs[1], y, altitude_m)]
    if land_s > 0:
        corners.append((*corners[-1][:2], 0.0))
    corners_a = np.asarray(corners)
    seg = np.linalg.norm(np.diff(corners_a, axis=0), axis=1)
    vertical = np.arange(len(seg)) == 0
    if land_s > 0:
        vertical[-1] = True
    speeds = np.where(vertical, climb_m_s, speed_m_s)
    t_corner = np.concatenate([[ground_s], ground_s + np.cumsum(seg / speeds)])
    if land_s > 0:
        corners_a = np.vstack([corners_a, corners_a[-1:]])
        t_corner = np.append(t_corner, t_corner[-1] + land_s)
    t = np.arange(0.0, t_corner[-1], 1.0 / rate_hz)
    return np.column_stack([np.interp(t, t_corner, corners_a[:, k]) for k in range(3)])


def shadowing_db(step_m: FloatArray, sigma_db: float, decorrelation_m: float,
                 rng: np.random.Generator) -> FloatArray:
    """Gudmundson shadowing (N,) dB along a path with ``step_m`` (N,) metres between samples
    (step_m[0] ignored): AR(1) with rho_k = exp(-step_k / dc), stationary variance sigma^2."""
    rho = np.exp(-np.asarray(step_m, dtype=float) / decorrelation_m)
    innovation = rng.standard_normal(len(rho)) * sigma_db * np.sqrt(1.0 - rho ** 2)
    x = np.empty(len(rho))
    x[0] = rng.standard_normal() * sigma_db
    for k in range(1, len(rho)):
        x[k] = rho[k] * x[k - 1] + innovation[k]
    return x


def _low_quality_mask(n: int, share: float, stretch: int,
                      rng: np.random.Generator) -> npt.NDArray[np.bool_]:
    """Stretches of ``stretch`` samples, at random places, covering about ``share`` of n."""
    mask = np.zeros(n, dtype=bool)
    while mask.mean() < share:
        start = int(rng.integers(0, max(n - stretch, 1)))
        mask[start:start + stretch] = True
    return mask


def write_flight_csv(path: Path, *, seed: int = 1, origin: GeoOrigin | None = None,
                     width_m: float = 400.0, height_m: float = 400.0, spacing_m: float = 40.0,
                     altitude_m: float = 40.0, speed_m_s: float = 7.2, rate_hz: float = 30.0,
                     target_enu_m: tuple[float, float, float] = (260.0, 170.0, 0.0),
                     a_db: float = 60.0, exponent: float = 4.0, sigma_db: float = 7.0,
                     decorrelation_m: float = 30.0, dropout_pct: float = 10.0,
                     low_quality_pct: float = 30.0, land_s: float = 0.0,
                     gps_noise_m: float = 0.0, alt_noise_m: float = 0.0) -> SyntheticFlight:
    """Write the flight (see the module docstring) as a CSV; altitudes AMSL on ``origin``'s
    datum. The defaults give about 20,000 rows (a 400 x 400 m survey at 7.2 m/s)."""
    origin = origin or GeoOrigin(lat_deg=35.7275, lon_deg=-78.696, alt_m=100.0)
    rng = np.random.default_rng(seed)
    enu = lawnmower_path_enu_m(width_m, height_m, spacing_m, altitude_m, speed_m_s, rate_hz,
                               land_s=land_s)
    n = len(enu)
    standing = int(np.sum(enu[:, 2] == 0.0))
    horizontal_m = float(np.sum(np.hypot(*np.diff(enu[:, :2], axis=0).T)))
    step = np.concatenate([[0.0], np.linalg.norm(np.diff(enu, axis=0), axis=1)])
    distance = np.maximum(np.linalg.norm(enu - np.asarray(target_enu_m), axis=1), 1.0)
    rssi = a_db - 10.0 * exponent * np.log10(distance) + shadowing_db(
        step, sigma_db, decorrelation_m, rng)
    low = _low_quality_mask(n, low_quality_pct / 100.0, int(20 * rate_hz), rng)
    quality = np.where(low, rng.uniform(0.0, LOW_QUALITY - 0.05, n), rng.uniform(0.6, 1.0, n))
    rssi = np.where(low, rng.uniform(rssi.min(), rssi.max(), n), rssi)
    lost = rng.random(n) < dropout_pct / 100.0
    noise_m = np.array([gps_noise_m, gps_noise_m, alt_noise_m])
    logged = enu + (rng.normal(0.0, 1.0, enu.shape) * noise_m if noise_m.any() else 0.0)
    geo = enu_to_wgs84(np.column_stack([logged[:, :2], np.zeros(n)]), origin)
    with path.open("w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        w.writerow(["time", "lat", "lon", "alt", "rssi_db", "quality"])
        for k in range(n):
            w.writerow([f"{k / rate_hz:.4f}", f"{geo[k, 0]:.8f}", f"{geo[k, 1]:.8f}",
                        f"{origin.alt_m + logged[k, 2]:.2f}",
                        "" if lost[k] else f"{rssi[k]:.1f}", f"{quality[k]:.3f}"])
    return SyntheticFlight(path=path, target_enu_m=target_enu_m, a_db=a_db, exponent=exponent,
                           sigma_db=sigma_db, decorrelation_m=decorrelation_m, rows=n,
                           lost=int(lost.sum()), low_quality=int(low.sum()),
                           standing=standing, horizontal_m=horizontal_m)
