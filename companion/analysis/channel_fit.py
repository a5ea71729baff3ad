"""The channel of a log whose path loss is unknown, fitted with the emitter's position.

Eq. (1) with d0 = 1 m in the log's own RSSI units (dBm, or uncalibrated dB):
RSSI_i = A - 10 n log10(d_i(p)) + X_i, A the RSSI at 1 m, n the exponent, d_i the 3D distance
(metres) from anchor i to the emitter p = (east, north, target up) in ENU metres. For a given p
the model is linear in (A, n), so both come from a least-squares regression in closed form;
the fit minimises that regression's residual sum of squares over (east, north) (the profile
likelihood under Gaussian shadowing): a grid over the searched box, then Nelder-Mead from the
grid's best point. The anchors are the log's travel bins (every reading through its bin's dB
mean), so a hover does not outweigh the path.

The residuals of every reading at the fit give sigma (dB) and the decorrelation distance dc
(metres): their autocorrelation along the path, on 1 m steps of travel, fitted to
c exp(-lag / dc) (Gudmundson's model; c < 1 when part of the scatter is uncorrelated).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from scipy.optimize import minimize, minimize_scalar

from companion.channel import PathLossModel
from companion.errors import FieldLogError

FloatArray = npt.NDArray[np.float64]

GRID = 41
"""Grid points per side of the searched box before the local refinement."""
LAG_STEP_M = 1.0
"""Travel step (metres) of the residuals' autocorrelation."""
MAX_LAG_M = 300.0
"""Longest lag (metres) of the autocorrelation."""
RHO_FLOOR = 0.1
"""The exponential is fitted over lags up to the first whose autocorrelation is below this."""


@dataclass(frozen=True, kw_only=True)
class ChannelFit:
    """The fitted channel: ``position_enu_m`` (3,) ENU metres; ``a_db`` RSSI at 1 m and
    ``exponent`` n; ``sigma_db`` the residual standard deviation of one reading and
    ``anchor_sigma_db`` of one bin (dB); ``decorrelation_m`` dc and ``correlated_share`` c of
    the residuals' autocorrelation (NaN if too short a log); ``lags_m``, ``autocorrelation``
    the measured curve; ``travel_m`` and ``residual_db`` (N,) each usable reading's travel
    (metres) and residual (dB); ``at_edge`` when the best position lies on the searched box's
    edge (the emitter may be farther out); counts of anchors and readings used."""

    position_enu_m: FloatArray
    a_db: float
    exponent: float
    sigma_db: float
    anchor_sigma_db: float
    decorrelation_m: float
    correlated_share: float
    lags_m: FloatArray
    autocorrelation: FloatArray
    travel_m: FloatArray
    residual_db: FloatArray
    at_edge: bool
    anchors: int
    readings: int

    def model(self) -> PathLossModel:
        """Eq. (1) with the fitted parameters: Ptx - PL0 = A at d0 = 1 m, sigma of a bin."""
        return PathLossModel(tx_power_dbm=self.a_db, pl0_db=0.0, d0_m=1.0,
                             exponent=self.exponent, shadowing_sigma_db=self.anchor_sigma_db)


def _regress(x: FloatArray, y: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Rows of y = A + n x (x = -10 log10 d, shapes (..., M)): A, n and the residual sum."""
    m = x.shape[-1]
    sx, sy = x.sum(-1), y.sum(-1)
    sxx, sxy = (x * x).sum(-1), (x * y).sum(-1)
    det = m * sxx - sx * sx
    n = np.where(det > 0, (m * sxy - sx * sy) / np.where(det > 0, det, 1.0), 0.0)
    a = (sy - n * sx) / m
    resid = y - a[..., None] - n[..., None] * x
    return a, n, (resid * resid).sum(-1)


def _x(positions_enu_m: FloatArray, east_north: FloatArray, up_m: float) -> FloatArray:
    """-10 log10 of the 3D distances (..., M) from candidate points (..., 2) to the anchors."""
    d = positions_enu_m[:, :2] - east_north[..., None, :]
    dz = positions_enu_m[:, 2] - up_m
    return -5.0 * np.log10(np.maximum((d * d).sum(-1) + dz * dz, 1e-6))


def profile_fit(positions_enu_m: FloatArray, rssi_db: FloatArray, target_up_m: float,
                box_m: tuple[float, float, float, float]) -> tuple[FloatArray, float, float,
                                                                    bool]:
    """The (east, north) minimising the residual sum of the (A, n) regression inside
    ``box_m`` = (east_min, east_max, north_min, north_max), metres; returns the position (3,),
    A (dB), n and whether it lies on the box's edge."""
    e0, e1, n0, n1 = box_m
    ee, nn = np.meshgrid(np.linspace(e0, e1, GRID), np.linspace(n0, n1, GRID))
    grid = np.stack([ee.ravel(), nn.ravel()], axis=-1)
    _, _, rss = _regress(_x(positions_enu_m, grid, target_up_m), rssi_db)
    lo, hi = np.array([e0, n0]), np.array([e1, n1])

    def cost(p: FloatArray) -> float:
        q = np.clip(p, lo, hi)
        outside = float(np.sum((p - q) ** 2))  # keeps the simplex inside the box
        return float(_regress(_x(positions_enu_m, q, target_up_m), rssi_db)[2]) + outside

    step = (hi - lo) / (GRID - 1)
    start = grid[int(np.argmin(rss))]
    simplex = np.array([start, start + [step[0], 0.0], start + [0.0, step[1]]])
    best = np.clip(minimize(cost, start, method="Nelder-Mead",
                            options={"initial_simplex": simplex, "xatol": 0.05,
                                     "fatol": 1e-9, "maxiter": 400}).x, lo, hi)
    a, n, _ = _regress(_x(positions_enu_m, best, target_up_m), rssi_db)
    edge = bool(np.any(np.abs(best - lo) < step / 2) or np.any(np.abs(best - hi) < step / 2))
    return np.array([best[0], best[1], target_up_m]), float(a), float(n), edge


def autocorrelation_along_path(travel_m: FloatArray,
                               residual_db: FloatArray) -> tuple[FloatArray, FloatArray]:
    """The residuals' autocorrelation at lags 0, 1, 2, ... m of travel (up to ``MAX_LAG_M``):
    residuals averaged over 1 m steps of travel, pairs of steps that both hold one."""
    cell = np.floor(travel_m / LAG_STEP_M).astype(np.int64)
    cell -= cell.min()
    count = np.bincount(cell)
    mean = np.bincount(cell, residual_db) / np.maximum(count, 1)
    r = np.where(count > 0, mean - residual_db.mean(), np.nan)
    has = np.isfinite(r)
    r0 = np.where(has, r, 0.0)
    var = float(np.sum(r0 * r0) / max(int(has.sum()), 1))
    lags = int(min(MAX_LAG_M / LAG_STEP_M, len(r) - 2))
    rho = np.empty(max(lags + 1, 0))
    for k in range(len(rho)):
        pairs = has[: len(r) - k] & has[k:]
        rho[k] = float(np.sum(r0[: len(r) - k] * r0[k:]) / max(int(pairs.sum()), 1)) / var
    return np.arange(len(rho), dtype=float) * LAG_STEP_M, rho


def exponential_decorrelation(lags_m: FloatArray, rho: FloatArray) -> tuple[float, float]:
    """dc (metres) and c of rho(lag) = c exp(-lag / dc), least squares over the lags from the
    first step to the first one below ``RHO_FLOOR``; NaN, NaN with fewer than 3 such lags."""
    below = np.flatnonzero(rho < RHO_FLOOR)
    end = int(below[0]) if len(below) else len(rho)
    lag, r = lags_m[1:end], rho[1:end]
    if len(lag) < 3:
        return math.nan, math.nan

    def misfit(log_dc: float) -> float:
        e = np.exp(-lag / math.exp(log_dc))
        c = float(e @ r / (e @ e))  # the best c for this dc, in closed form
        return float(np.sum((r - c * e) ** 2))

    span = lags_m[end - 1]
    res = minimize_scalar(misfit, bounds=(math.log(LAG_STEP_M / 10), math.log(100 * span)),
                          method="bounded")
    dc = math.exp(res.x)
    e = np.exp(-lag / dc)
    return dc, float(e @ r / (e @ e))


def fit_channel(anchor_enu_m: FloatArray, anchor_rssi_db: FloatArray,
                reading_enu_m: FloatArray, reading_rssi_db: FloatArray,
                reading_travel_m: FloatArray, target_up_m: float,
                box_m: tuple[float, float, float, float]) -> ChannelFit:
    """Fit A, n and the position on the bins (``anchor_*``, (M, 3) and (M,)), then sigma and
    dc from the residuals of the readings (``reading_*``: (N, 3), (N,) with NaN = lost, and
    travel (N,) metres). Raises FieldLogError with fewer than 4 bins."""
    usable = np.isfinite(reading_rssi_db)
    if len(anchor_rssi_db) < 4:
        raise FieldLogError(f"only {len(anchor_rssi_db)} travel bins with a reading: too few "
                            f"to fit the channel (lower --bin-m or --min-quality)")
    position, a, n, edge = profile_fit(anchor_enu_m, anchor_rssi_db, target_up_m, box_m)
    anchor_resid = anchor_rssi_db - a - n * _x(anchor_enu_m, position[:2], target_up_m)
    xr = _x(reading_enu_m[usable], position[:2], target_up_m)
    resid = reading_rssi_db[usable] - a - n * xr
    travel = reading_travel_m[usable]
    lags, rho = autocorrelation_along_path(travel, resid)
    dc, share = exponential_decorrelation(lags, rho)
    dof = max(len(anchor_rssi_db) - 4, 1)  # A, n, east, north
    return ChannelFit(position_enu_m=position, a_db=a, exponent=n,
                      sigma_db=float(np.sqrt(np.mean(resid ** 2))),
                      anchor_sigma_db=float(np.sqrt(np.sum(anchor_resid ** 2) / dof)),
                      decorrelation_m=dc, correlated_share=share, lags_m=lags,
                      autocorrelation=rho, travel_m=travel, residual_db=resid, at_edge=edge,
                      anchors=len(anchor_rssi_db), readings=int(usable.sum()))
