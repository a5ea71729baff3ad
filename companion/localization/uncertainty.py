"""An honest error for a fix: the posterior of the emitter's position about the estimate.

The CRLB (:mod:`~companion.localization.bounds`) is a floor: at 4 dB of shadowing a fix is
often several bounds away (a wrong side of a row, a pinned corner, the bend of the likelihood
far from the anchors). What covers the real error is the posterior of the emitter's (east,
north) position given every reading so far, under the model the estimators assume (eq. 1 with
the mission's exponent, PL0 and sigma, independent log-normal shadowing) and a flat prior over
the survey area grown by ``PRIOR_MARGIN`` (``SolverOptions.area``; the whole plane without
it):

    p(x | rho) ~ exp(-sum_k (ln rho_k - ln d_k(x))^2 / (2 beta^2)),  beta = sigma ln 10 / (10 n)

(with PL0 unknown, ML-PL0, the log offset is integrated out under a flat prior, which leaves the
residuals about their mean). For ANY estimator's fix x_hat, the circle about x_hat holding 95 %
of that posterior holds the emitter in 95 % of flights drawn from the prior: the posterior's
mass of a region chosen from the data is, averaged over the flights, the probability that the
region holds the emitter. So one computation serves every strategy, the paper's eight too;
their estimate only moves the circle's centre.

It is computed on a ``POSTERIOR_GRID`` x ``POSTERIOR_GRID`` grid (cell centres) over a window
about the posterior's mode (ML refined from the estimate), ``WINDOW_SIGMAS`` times the CRLB's
largest standard deviation there, clipped to the prior's rectangle, and grown where a coarse
grid of the same size over the whole prior finds mass outside it (a cell weighing more than
e^-``SIGNIFICANT_LOG_WEIGHT`` of the likeliest: the near-mirror image about a nearly straight
row of anchors, a corner the likelihood bends into, a posterior wider than the CRLB; kernels in
:mod:`~companion.localization.posterior_grid`). The distances are from the estimate, wherever
it lies. An update costs at most two grids, O(anchors x POSTERIOR_GRID^2).

No radius while the anchors with a reading lie on one line (their spread about their
best-fit line below ``SolverOptions.min_anchor_spread_m``, the rule of the LLS and of ML-PL0's
fixes): the readings are then mirror-symmetric about the line, so which side the emitter is
on, and with it the posterior's shape across the line, comes from the prior alone. The
posterior is right for emitters drawn from the prior, but a team cannot check the prior (on the
missions' survey the first track runs along the area's edge, and the grid's corner and edge
targets fell short: docs/localization.md, "No radius on one line").

Outputs:

* ``radius95_m``: the 95 % quantile of |x - x_hat| under the posterior (the circle, not the
  ellipse: one number a team can draw);
* ``covariance_m2``: E[(x - x_hat)(x - x_hat)^T | rho], the (east, north) mean-square error
  matrix about the estimate (it includes the estimate's offset from the posterior's centre), and
  its trace's root the predicted RMS error.

The model's sigma is raised by the fit's residual chi-square where the readings disagree with it
(``beta^2 max(1, chi2_min / dof)`` with dof = readings - 2, or - 3 with PL0 unknown, once dof >=
``MIN_DOF``), so a channel noisier than assumed widens the region instead of hiding in it.

Where an estimator gives its own covariance instead (ML-CH's sandwich), the 95 % radius is the
radius of the circle about the estimate holding 95 % of the zero-mean bivariate normal of that
covariance (:func:`~companion.localization.circular_error.circle_radius_m`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from companion.localization import posterior_grid
from companion.localization.area import AreaBox
from companion.localization.bounds import covariance_bound_m2, fisher_information
from companion.localization.circular_error import circle_radius_m
from companion.localization.fix import SolverOptions
from companion.localization.ml import refine_ml
from companion.localization.strategies import History, Strategy
from companion.localization.wlls import line_spread_moments_m

FloatArray = npt.NDArray[np.float64]

COVERAGE = 0.95
"""The share of the posterior (or of the normal) the stated radius holds."""
POSTERIOR_GRID = 31
"""Grid points per side of the posterior window (and of the coarse grid over the prior)."""
WINDOW_SIGMAS = 8.0
"""Half-width of the window in the CRLB's largest standard deviation at the fix."""
SIGNIFICANT_LOG_WEIGHT = 14.0
"""A coarse cell outside the window whose posterior weight is above e^-14 (1e-6) of the
likeliest's grows the window to hold it. A normal posterior as wide as the CRLB says weighs
e^-32 at the window's edge, so only mass the window would have cut off grows it."""
PRIOR_MARGIN = 0.05
"""The flat prior's rectangle is the survey area grown by this share of its shorter side on
every side (15 m for the paper's 300 m survey): an emitter on the survey's edge, as the
target grid puts many, would otherwise have its side of the posterior cut off (coverage of edge
targets 0.83-0.92 with the bare area, 0.93-0.96 with the margin, benchmarks/coverage.py)."""
MIN_DOF = 10
"""Residual degrees of freedom from which the chi-square may raise sigma."""
_MIN_WINDOW_M = 1e-3
"""The smallest window half-width (metres): a finer posterior is a point."""


@dataclass(frozen=True, kw_only=True)
class ErrorModel:
    """The model the posterior assumes: eq. (1)'s ``exponent``, the shadowing ``sigma_db`` (dB)
    and whether PL0 is unknown (ML-PL0)."""

    exponent: float
    sigma_db: float
    unknown_pl0: bool = False

    @property
    def beta(self) -> float:
        """Standard deviation of ln(range) the shadowing gives (dimensionless)."""
        return self.sigma_db * math.log(10.0) / (10.0 * self.exponent)


@dataclass(frozen=True)
class PredictedError:
    """``covariance_m2`` (..., 2, 2) the mean-square error matrix about the estimate (m^2),
    ``radius95_m`` (...) the radius holding the emitter with probability ``COVERAGE``
    (metres); NaN without an estimate, and while the anchors lie on one line."""

    covariance_m2: FloatArray
    radius95_m: FloatArray

    @property
    def rms_m(self) -> FloatArray:
        """sqrt(trace(covariance)) (...), metres: the predicted RMS error."""
        return np.sqrt(np.abs(np.trace(self.covariance_m2, axis1=-2, axis2=-1)))


def error_model(exponent: float, sigma_db: float, strategy: Strategy) -> ErrorModel:
    """The posterior's model for ``strategy``'s fixes: the assumed eq. (1) exponent and
    shadowing sigma (dB), PL0 unknown where the strategy estimates it
    (``Strategy.unknown_pl0``)."""
    return ErrorModel(exponent=exponent, sigma_db=sigma_db, unknown_pl0=strategy.unknown_pl0)


def own_error(covariance_m2: FloatArray) -> PredictedError:
    """The error an estimator states with its own (east, north) covariance (..., 2, 2; m^2;
    ML-CH's sandwich): that matrix and the radius of the circle holding ``COVERAGE`` of its
    zero-mean normal (metres). The flight's localizer and the active search's Monte Carlo
    both take ML-CH's radius from here."""
    cov = np.asarray(covariance_m2, dtype=float)
    return PredictedError(cov, np.asarray(circle_radius_m(cov), dtype=float))


def predicted_error(history: History, estimate_enu_m: FloatArray, options: SolverOptions,
                    model: ErrorModel) -> PredictedError:
    """The error of a tracker's reported estimate (..., 3) (fresh or held; ENU metres, NaN:
    none) given every reading of ``history``: :func:`posterior_error` with ``options``'s
    survey area as the prior, its window about the posterior's mode (ML refined from the
    estimate, :func:`refine_ml`). ``benchmarks/coverage.py`` and the active search's Monte
    Carlo call this; the flight's localizer :func:`shared_predicted_error`."""
    estimate = np.asarray(estimate_enu_m, dtype=float)
    batch = np.broadcast_shapes(estimate.shape[:-1], history.ranges_m.shape[:-1])
    if model.sigma_db == 0 or not _off_line(history.positions_enu_m, history.ranges_m,
                                            options).any():
        return posterior_error(history.positions_enu_m, history.ranges_m, estimate, model,
                               options)
    mode = refine_ml(history.positions_enu_m, history.ranges_m, (estimate,), estimate[..., 2],
                     area=options.area, unknown_pl0=model.unknown_pl0)
    centre = np.where(mode.ok[..., None], mode.position_enu_m,
                      np.broadcast_to(estimate, (*batch, 3)))
    return posterior_error(history.positions_enu_m, history.ranges_m, estimate, model,
                           options, centre)


def shared_predicted_error(history: History, estimates_enu_m: FloatArray,
                           options: SolverOptions, model: ErrorModel) -> PredictedError:
    """:func:`predicted_error` of several estimates (B, 3) (ENU metres; NaN rows: none) given
    the same readings, as a flight's trackers have them: one posterior, its window about the
    likeliest mode ML refines from all of them, and each estimate's circle on it (B,). The
    posterior does not depend on the estimates, so this is one grid instead of B."""
    est = np.asarray(estimates_enu_m, dtype=float).reshape(-1, 3)
    active = np.isfinite(est).all(axis=1)
    cov = np.full((len(est), 2, 2), np.nan)
    radius = np.full(len(est), np.nan)
    anchors = history.positions_enu_m
    if not active.any() or not _off_line(anchors, history.ranges_m, options):
        return PredictedError(cov, radius)
    if model.sigma_db == 0:
        return posterior_error(anchors, history.ranges_m, est, model, options)
    starts = tuple(est[active])
    mode = refine_ml(anchors, history.ranges_m, starts, starts[0][2], area=options.area,
                     unknown_pl0=model.unknown_pl0)
    centre = np.asarray(mode.position_enu_m if bool(mode.ok) else starts[0], dtype=float)
    half, reach = _window_half_m(anchors, centre[None, :], model)
    frame, box, prior = _windows(centre[None, :], half, reach, options.area)
    if not np.isfinite(half).all():
        return PredictedError(cov, radius)
    posterior_grid.shared_posterior(
        anchors, np.log(history.ranges_m), float(starts[0][2]), centre, frame, box[0],
        prior[0], model.beta, model.unknown_pl0, POSTERIOR_GRID, MIN_DOF,
        SIGNIFICANT_LOG_WEIGHT, COVERAGE, est, active, cov, radius)
    return PredictedError(cov, radius)


def posterior_error(anchors_enu_m: FloatArray, ranges_m: FloatArray, estimate_enu_m: FloatArray,
                    model: ErrorModel, options: SolverOptions,
                    centre_enu_m: FloatArray | None = None) -> PredictedError:
    """The posterior's error about ``estimate_enu_m`` (..., 3) given every reading: anchors
    (N, 3) shared by the batch, ``ranges_m`` (..., N) (NaN = no reading); ENU metres; the prior
    and the straight-line rule from ``options`` (``area``, ``min_anchor_spread_m``).

    The window is centred on ``centre_enu_m`` (..., 3), the posterior's mode where known (the
    estimate by default): it must hold the posterior's mass, wherever the estimate lies (an LLS
    fix can lie many posterior widths from it). Without shadowing the error is 0.
    """
    estimate = np.asarray(estimate_enu_m, dtype=float)
    ranges = np.asarray(ranges_m, dtype=float)
    batch = np.broadcast_shapes(estimate.shape[:-1], ranges.shape[:-1])
    anchors = np.asarray(anchors_enu_m, dtype=float)
    off = np.broadcast_to(_off_line(anchors, ranges, options), batch)
    has = np.isfinite(estimate).all(axis=-1) & off
    if model.sigma_db == 0:
        zero = np.where(has, 0.0, np.nan)
        return PredictedError(np.broadcast_to(zero[..., None, None], (*batch, 2, 2)).copy(),
                              np.broadcast_to(zero, batch).copy())
    est = np.broadcast_to(estimate, (*batch, 3)).reshape(-1, 3)
    log_range = np.log(np.broadcast_to(ranges, (*batch, ranges.shape[-1]))).reshape(
        -1, ranges.shape[-1])
    centre = est if centre_enu_m is None else np.broadcast_to(
        np.asarray(centre_enu_m, dtype=float), (*batch, 3)).reshape(-1, 3)
    half, reach = _window_half_m(anchors, centre, model)
    frame, box, prior = _windows(centre, half, reach, options.area)
    cov = np.full((len(est), 2, 2), np.nan)
    radius = np.full(len(est), np.nan)
    active = (np.broadcast_to(has, batch).reshape(-1) & np.isfinite(centre).all(axis=-1)
              & np.isfinite(half))
    posterior_grid.posterior_rows(anchors, log_range, est, np.nan_to_num(centre), frame, box,
                                  prior, model.beta, model.unknown_pl0, POSTERIOR_GRID, MIN_DOF,
                                  SIGNIFICANT_LOG_WEIGHT, COVERAGE, active, cov, radius)
    return PredictedError(cov.reshape(*batch, 2, 2), radius.reshape(batch))


def _off_line(anchors: FloatArray, ranges_m: FloatArray,
              options: SolverOptions) -> npt.NDArray[np.bool_]:
    """Whether the anchors with a reading (``ranges_m`` (..., N) not NaN) spread at least
    ``options.min_anchor_spread_m`` about their best-fit line (...)."""
    xy = anchors[:, :2] - anchors[:1, :2]
    moments = np.column_stack([np.ones(len(xy)), xy])
    read = np.isfinite(ranges_m).astype(float)
    scatter = np.einsum("...k,ki,kj->...ij", read, moments, moments)
    return np.asarray(line_spread_moments_m(scatter) >= options.min_anchor_spread_m)


def _window_half_m(anchors: FloatArray, centre: FloatArray,
                   model: ErrorModel) -> tuple[FloatArray, FloatArray]:
    """Half-width of each row's window (B,) and of the box that bounds its posterior without
    an area (B,), metres: WINDOW_SIGMAS x the CRLB's largest standard deviation at the
    window's centre, at most the reach, twice the farthest anchor's distance (which holds the
    mode's mirror image about any line through the anchors); the reach where the bound is
    singular (one row of anchors)."""
    at = np.nan_to_num(centre)
    cov = covariance_bound_m2(fisher_information(anchors, at, model.exponent, model.sigma_db,
                                                 unknown_pl0=model.unknown_pl0))
    eig = np.linalg.eigvalsh(np.nan_to_num(cov, nan=0.0))[..., -1]
    sigma = np.where(np.isnan(cov).any(axis=(-2, -1)), np.inf, np.sqrt(np.maximum(eig, 0.0)))
    reach = np.maximum(2.0 * np.max(np.linalg.norm(at[:, None, :2] - anchors[None, :, :2],
                                                   axis=-1), axis=1), 1.0)
    return np.maximum(np.minimum(WINDOW_SIGMAS * sigma, reach), _MIN_WINDOW_M), reach


def _windows(centre: FloatArray, half: FloatArray, reach: FloatArray,
             area: AreaBox | None) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Each row's window and prior box: the frame (origin east, north, along east, north) (4,)
    and the boxes (u_lo, u_hi, v_lo, v_hi) (B, 4) in it, metres. With an area, the area's own
    frame, the prior's rectangle (the area grown by PRIOR_MARGIN; the prior is flat inside it
    and 0 outside) and the square about the centre's nearest point in it, cut to it; without,
    ENU and the squares about the centre of half-widths ``half`` and ``reach``."""
    h = np.nan_to_num(half, posinf=0.0)
    if area is None:
        frame = np.array([0.0, 0.0, 1.0, 0.0])
        c = np.nan_to_num(centre[:, :2])

        def square(w: FloatArray) -> FloatArray:
            return np.stack([c[:, 0] - w, c[:, 0] + w, c[:, 1] - w, c[:, 1] + w], axis=1)

        return frame, square(h), square(reach)
    frame = np.array([*area.corner_enu_m, *area.along])
    grow = PRIOR_MARGIN * min(area.width_m, area.height_m)
    u_lo, u_hi, v_lo, v_hi = -grow, area.width_m + grow, -grow, area.height_m + grow
    c = area.to_local(np.nan_to_num(centre))
    cu, cv = np.clip(c[:, 0], u_lo, u_hi), np.clip(c[:, 1], v_lo, v_hi)
    box = np.stack([np.maximum(cu - h, u_lo), np.minimum(cu + h, u_hi),
                    np.maximum(cv - h, v_lo), np.minimum(cv + h, v_hi)], axis=1)
    return frame, box, np.tile([u_lo, u_hi, v_lo, v_hi], (len(box), 1))
