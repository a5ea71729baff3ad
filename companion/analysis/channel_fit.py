"""The channel of a log whose path loss is unknown, fitted with the emitter's position.

Eq. (1) with d0 = 1 m in the log's own RSSI units (dBm, or uncalibrated dB):
RSSI_i = A - 10 n log10(d_i(p)) + X_i, A the RSSI at 1 m, n the exponent, d_i the 3D distance
(metres) from anchor i to the emitter p = (east, north, target up) in ENU metres. The fit is
ML-CH's (:mod:`companion.localization.ml_channel`: robust, (A, n) eliminated in closed form, the
sandwich covariance, the outside-the-survey test), on the log's travel bins (every reading
through its bin's dB mean, so a hover does not outweigh the path), constrained to the area
flown unless the test finds the emitter outside it.

The residuals of every reading at the fit give sigma (dB) and the decorrelation distance dc
(metres): their autocorrelation along the path, on 1 m steps of travel, fitted to
c exp(-lag / dc) (Gudmundson's model; c < 1 when part of the scatter is uncorrelated). That dc,
measured at readings 1 m apart, then sets the correlation of the fit's covariance (the bins
alone, 10 m apart, see it poorly).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from scipy.optimize import minimize_scalar

from companion.channel import PathLossModel
from companion.errors import FieldLogError
from companion.localization.area import AreaBox
from companion.localization.fix import NoFix
from companion.localization.ml_channel import ChannelFit as MlChannelFit
from companion.localization.ml_channel import fit_channel as fit_ml_channel

FloatArray = npt.NDArray[np.float64]

NOMINAL_EXPONENT = 2.0
"""The bins' RSSI enter ML-CH as ranges 10^(-RSSI / (10 x this)): A = 0 dB at 1 m, n = 2;
ML-CH fits the offset and the ratio of the true exponent to this one."""
LAG_STEP_M = 1.0
"""Travel step (metres) of the residuals' autocorrelation."""
MAX_LAG_M = 300.0
"""Longest lag (metres) of the autocorrelation."""
RHO_FLOOR = 0.1
"""The exponential is fitted over lags up to the first whose autocorrelation is below this."""


@dataclass(frozen=True, kw_only=True)
class ChannelFit:
    """The fitted channel: ``position_enu_m`` (3,) ENU metres (outside the area flown where
    ``outside``, then ``direction`` is its compass point from the area's centre); ``a_db``
    RSSI at 1 m and ``exponent`` n; ``sigma_db`` the residual standard deviation of one
    reading and ``anchor_sigma_db`` ML-CH's robust scale of one bin (dB); ``decorrelation_m``
    dc and ``correlated_share`` c of the residuals' autocorrelation (NaN if too short a log);
    ``lags_m``, ``autocorrelation`` the measured curve; ``travel_m`` and ``residual_db`` (N,)
    each usable reading's travel (metres) and residual (dB); ``covariance_m2`` (2, 2) the
    fit's (east, north) sandwich covariance (m^2) with that dc; counts of anchors and
    readings used."""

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
    covariance_m2: FloatArray
    outside: bool
    direction: str
    anchors: int
    readings: int

    @property
    def predicted_error_m(self) -> float:
        """sqrt(trace(covariance)), metres: the RMS error the fit predicts for itself."""
        return float(np.sqrt(abs(np.trace(self.covariance_m2))))

    def model(self) -> PathLossModel:
        """Eq. (1) with the fitted parameters: Ptx - PL0 = A at d0 = 1 m, sigma of a bin."""
        return PathLossModel(tx_power_dbm=self.a_db, pl0_db=0.0, d0_m=1.0,
                             exponent=self.exponent, shadowing_sigma_db=self.anchor_sigma_db)


def _x(positions_enu_m: FloatArray, east_north: FloatArray, up_m: float) -> FloatArray:
    """-10 log10 of the 3D distances (..., M) from candidate points (..., 2) to the anchors."""
    d = positions_enu_m[:, :2] - east_north[..., None, :]
    dz = positions_enu_m[:, 2] - up_m
    return -5.0 * np.log10(np.maximum((d * d).sum(-1) + dz * dz, 1e-6))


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
                reading_travel_m: FloatArray, target_up_m: float, area: AreaBox) -> ChannelFit:
    """Fit A, n and the position on the bins (``anchor_*``, (M, 3) and (M,)) inside ``area``
    (or outside it, where ML-CH's test says so), then sigma and dc from the residuals of the
    readings (``reading_*``: (N, 3), (N,) with NaN = lost, and travel (N,) metres), and the
    fit's covariance with that dc. Raises FieldLogError when the bins cannot give a fit."""
    ranges = 10.0 ** (-np.asarray(anchor_rssi_db, dtype=float) / (10.0 * NOMINAL_EXPONENT))
    centre = area.from_local(np.array([area.width_m / 2, area.height_m / 2]))
    start = (np.array([centre[0], centre[1], target_up_m]),)
    first = fit_ml_channel(anchor_enu_m, ranges, start, target_up_m, area=area,
                           covariance=False)
    if not bool(first.ok):
        reason = NoFix(int(first.no_fix))
        why = ("the readings do not fall off with distance from any point in or near the "
               "area flown: the emitter may lie far outside it, or the RSSI column is not "
               "the emitter's" if reason is NoFix.CHANNEL_UNIDENTIFIED else
               "too few, or on one line")
        raise FieldLogError(f"{len(anchor_rssi_db)} travel bins give no channel fit "
                            f"({reason.name}: {why}; check --min-quality, --bin-m or the RSSI "
                            f"column)")
    # dc from every reading's residual at the first fit, then the fit again with it: the
    # covariance and the outside test depend on the correlation, the estimate hardly at all
    resid, travel = _reading_residuals(first, reading_enu_m, reading_rssi_db, reading_travel_m,
                                       target_up_m)
    lags, rho = autocorrelation_along_path(travel, resid)
    dc, share = exponential_decorrelation(lags, rho)
    final = fit_ml_channel(anchor_enu_m, ranges, (first.position_enu_m,), target_up_m,
                           area=area, decorrelation_m=dc if math.isfinite(dc) else None)
    if not bool(final.ok):
        final = first
    resid, travel = _reading_residuals(final, reading_enu_m, reading_rssi_db, reading_travel_m,
                                       target_up_m)
    position = np.asarray(final.position_enu_m)
    return ChannelFit(position_enu_m=position, a_db=_a_db(final),
                      exponent=float(final.exponent(NOMINAL_EXPONENT)),
                      sigma_db=float(np.sqrt(np.mean(resid ** 2))),
                      anchor_sigma_db=float(final.sigma_db(NOMINAL_EXPONENT)),
                      decorrelation_m=dc, correlated_share=share, lags_m=lags,
                      autocorrelation=rho, travel_m=travel, residual_db=resid,
                      covariance_m2=np.asarray(final.covariance_m2), outside=bool(final.outside),
                      direction=str(final.direction()), anchors=len(anchor_rssi_db),
                      readings=len(resid))


def _a_db(fit: MlChannelFit) -> float:
    """A (RSSI at 1 m, the log's units) of an ML-CH fit of the nominal ranges: minus the PL0
    correction, the nominal model having A = 0."""
    return -float(fit.pl0_correction_db(NOMINAL_EXPONENT))


def _reading_residuals(fit: MlChannelFit, reading_enu_m: FloatArray,
                       reading_rssi_db: FloatArray, reading_travel_m: FloatArray,
                       target_up_m: float) -> tuple[FloatArray, FloatArray]:
    """Residuals (dB) of the usable readings about the fitted model, and their travel (m)."""
    usable = np.isfinite(reading_rssi_db)
    x = _x(reading_enu_m[usable], np.asarray(fit.position_enu_m)[:2], target_up_m)
    resid = reading_rssi_db[usable] - _a_db(fit) - float(fit.exponent(NOMINAL_EXPONENT)) * x
    return resid, reading_travel_m[usable]
