"""The active search's primary estimator in the Monte Carlo, per trial, as a flight sees it.

During the survey the batched :class:`~companion.localization.Tracker` estimates; what the
search's rules read from it is what ``companion fly``'s ``LiveLocalizer`` reports
(:class:`SurveyWatch`): the stated 95 % radius and the matrix behind it, from the same
functions of :mod:`~companion.localization.uncertainty` (ML and ML-PL0: the posterior of every
reading about the fresh or held estimate, ``predicted_error``; ML-CH: its own sandwich
covariance grown to the profile likelihood's region, ``own_error``, which a batched tracker
does not compute, so it is computed here on the tracker's own problem with dc estimated from
the residuals when the flight's live ML-CH would estimate it (the anchors or the robust scale
moved 10 % since), and the last estimate otherwise), the last one kept where there is none (as
the flight keeps it), the misfit (not for ML-CH) and ML-CH's outside-the-survey flag (found by
its test, or fitted without the area since).

After the re-plan every trial has its own anchors: :class:`TrialRefit` refits the primary on
each trial's anchors at each new one, warm started from its previous estimate (ML-CH also
from its previous robust scale, without the area once it has found the emitter outside, as
its tracker does; the flight's trackers also start from the WLLS fix, for which the anchor of
the strongest reading stands in here).
Positions ENU metres, covariances m^2.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from companion.localization import History, Tracker, TrackerStep
from companion.localization.area import AreaBox
from companion.localization.estimators import MaximumLikelihoodChannel
from companion.localization.lls import SolverOptions
from companion.localization.ml import misfit, refine_ml
from companion.localization.ml_channel import ChannelProblem
from companion.localization.uncertainty import (
    PredictedError,
    error_model,
    own_error,
    predicted_error,
)

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]


class SurveyWatch:
    """What the search reads from the primary after each survey anchor, per trial (batch).

    ``area`` the survey (ML-CH's outside flag); ``exponent`` and ``sigma_db`` the assumed
    eq. (1) of the posterior and the misfit; the posterior's prior is the tracker's
    ``options.area``, as the flight's."""

    def __init__(self, tracker: Tracker, area: AreaBox, exponent: float, sigma_db: float) -> None:
        self.tracker, self.area = tracker, area
        self.exponent, self.sigma_db = exponent, sigma_db
        self.model = error_model(exponent, sigma_db, tracker.strategy)
        batch = tracker.batch_shape
        self.own = isinstance(tracker.strategy, MaximumLikelihoodChannel)
        self.covariance_m2 = np.full((*batch, 2, 2), np.nan)
        """The matrix behind the stated radius (the last one's where there is no new one)."""
        self.radius95_m = np.full(batch, np.nan)
        """The stated 95 % radius (metres; NaN before the first)."""
        self.released = np.zeros(batch, dtype=bool)
        rows = math.prod(batch)
        self._dc = np.full(rows, np.nan)
        self._dc_anchors = np.zeros(rows)
        self._dc_scale = np.zeros(rows)
        self._scale = np.full(rows, np.nan)

    def after(self, anchors_enu_m: FloatArray, ranges_m: FloatArray, step: TrackerStep,
              pending: BoolArray) -> tuple[FloatArray, BoolArray, FloatArray | None]:
        """After the tracker's update on ``anchors_enu_m`` (n, 3) and ``ranges_m`` (..., n):
        the stated 95 % radius (...) in metres (the flight's ``LiveEstimate.radius95_m``),
        the outside flag (...) and the misfit (...; None for ML-CH). Only ``pending`` rows
        (not re-planned yet) get a new radius."""
        outside = np.zeros(pending.shape, dtype=bool)
        residual = None
        if self.own:
            fresh = step.fix.ok & pending
            cov, outside = self._channel(anchors_enu_m, fresh)
            stated = own_error(np.where(fresh[..., None, None], cov, np.nan))
        else:
            estimate = np.where(pending[..., None], step.estimate_enu_m, np.nan)
            stated = predicted_error(History(anchors_enu_m, ranges_m), estimate,
                                     self.tracker.options, self.model)
            residual = misfit(anchors_enu_m, ranges_m, step.estimate_enu_m, self.exponent,
                              self.sigma_db)
        self._keep(stated)
        return self.radius95_m, outside, residual

    def _keep(self, stated: PredictedError) -> None:
        """Take the rows of ``stated`` that have a radius; the others keep their last."""
        new = np.isfinite(stated.radius95_m)
        self.radius95_m = np.where(new, stated.radius95_m, self.radius95_m)
        self.covariance_m2 = np.where(new[..., None, None], stated.covariance_m2,
                                      self.covariance_m2)

    @property
    def scale_ln(self) -> FloatArray:
        """ML-CH's robust scale (...) of each row's last fix (ln units; NaN before one)."""
        return self._scale.reshape(self.tracker.batch_shape)

    def _channel(self, anchors_enu_m: FloatArray, fresh: BoolArray
                 ) -> tuple[FloatArray, BoolArray]:
        """ML-CH's covariance of the ``fresh`` rows, the sandwich grown to the profile
        likelihood's region (NaN where it is singular: the flight then keeps the last), and its
        outside flag."""
        strategy = self.tracker.strategy
        assert isinstance(strategy, MaximumLikelihoodChannel)
        fit, batch, n = strategy.fit, fresh.shape, len(anchors_enu_m)
        if fit is None:  # before the third anchor: no fit
            return np.full((*batch, 2, 2), np.nan), np.zeros(batch, dtype=bool)
        ok = fit.ok
        self.released |= ok & fit.outside
        position = fit.position_enu_m
        outside = ok & (fit.outside | (self.released & ~self.area.contains(
            np.nan_to_num(position))))
        flat = fresh.reshape(-1)
        cov = np.asarray(fit.covariance_m2).reshape(-1, 2, 2).copy()  # found outside: its own
        todo = flat & ~np.isfinite(cov).all(axis=(1, 2))
        scale = fit.scale_ln.reshape(-1)
        rows = np.ascontiguousarray(np.column_stack([
            position[..., 0].reshape(-1), position[..., 1].reshape(-1),
            fit.log_offset.reshape(-1), fit.exponent_ratio.reshape(-1), scale]))
        # the live rule (MaximumLikelihoodChannel._decorrelation_m): estimate dc again once
        # the anchors or the previous robust scale moved by DC_REFRESH_FRACTION
        grow = MaximumLikelihoodChannel.DC_REFRESH_FRACTION
        with np.errstate(invalid="ignore"):
            steady = (np.isfinite(self._dc) & (n < (1.0 + grow) * self._dc_anchors)
                      & (np.abs(self._scale - self._dc_scale) <= grow * self._dc_scale))
        problem = strategy.problem
        renew = todo & ~steady
        if renew.any():
            full, _, used = problem.sandwich(rows, renew, None)
            cov = np.where(renew[:, None, None], full[:, :2, :2], cov)
            kept = renew & np.isfinite(used)
            self._dc = np.where(kept, used, self._dc)
            self._dc_anchors = np.where(kept, n, self._dc_anchors)
            self._dc_scale = np.where(kept, scale, self._dc_scale)
        for row in np.flatnonzero(todo & steady):  # a given dc per row: one call each
            one = np.zeros(len(flat), dtype=bool)
            one[row] = True
            full, _, _ = problem.sandwich(rows, one, float(self._dc[row]))
            cov[row] = full[row, :2, :2]
        # grown where the cost is not quadratic, as the flight's fit grows it: the rays stop
        # at the survey's edge unless the row fits without the area (released)
        grown = problem.grown(rows, np.where(todo[:, None, None], cov, np.nan),
                              ~self.released.reshape(-1), self.tracker.options.area)
        cov = np.where(todo[:, None, None], grown, cov)
        self._scale = np.where(ok.reshape(-1), scale, self._scale)
        return cov.reshape(*batch, 2, 2), outside


class TrialRefit:
    """The primary refitted on each trial's own anchors (rows of a flat batch)."""

    def __init__(self, strategy: str, solver: SolverOptions, z_t: FloatArray,
                 released: BoolArray, scale_ln: FloatArray | None = None) -> None:
        self.strategy, self.solver, self.z_t = strategy, solver, z_t
        self.released = released.copy()
        self.scale_ln = (np.full(z_t.shape, np.nan) if scale_ln is None
                         else np.asarray(scale_ln, dtype=float).copy())

    def __call__(self, rows: BoolArray, anchors_enu_m: FloatArray, ranges_m: FloatArray,
                 weights: FloatArray, estimate_enu_m: FloatArray) -> FloatArray:
        """The new estimates (R, 3) of ``rows`` (batch mask) from their anchors (R, S, 3),
        ranges (R, S) and 0/1 weights (R, S) (the anchors flown), warm started from
        ``estimate_enu_m`` (R, 3); a row without a fix keeps its estimate."""
        z = self.z_t[rows]
        if self.strategy != "ML-CH":
            # the flight's ML also starts from the WLLS fix of every anchor; here the anchor
            # of the strongest reading stands in for it (near the emitter, as ML-CH's own)
            flown = (weights > 0) & np.isfinite(ranges_m)
            nearest = np.argmin(np.where(flown, ranges_m, np.inf), axis=-1)
            strongest = np.take_along_axis(anchors_enu_m, nearest[:, None, None], axis=1)[:, 0]
            strongest = np.column_stack([strongest[:, :2], z])
            ml = refine_ml(anchors_enu_m, ranges_m, (estimate_enu_m, strongest), z,
                           area=self.solver.area, unknown_pl0=self.strategy == "ML-PL0",
                           weights=weights)
            return np.where(ml.ok[..., None], ml.position_enu_m, estimate_enu_m)
        spans = np.full(ranges_m.shape, self.solver.anchor_span_m)
        out = estimate_enu_m.copy()
        free = self.released[rows]
        for unbounded in (False, True):
            part = free == unbounded
            if not part.any():
                continue
            problem = ChannelProblem.of(anchors_enu_m[part], ranges_m[part], z[part],
                                        weights[part], spans[part])
            fit = problem.solve((estimate_enu_m[part],),
                                area=None if unbounded else self.solver.area,
                                scale_starts_ln=self.scale_ln[rows][part], covariance=False,
                                decorrelation_m=self.solver.decorrelation_m)
            out[part] = np.where(fit.ok[:, None], fit.position_enu_m, estimate_enu_m[part])
            index = np.flatnonzero(rows)[part]
            self.scale_ln[index] = np.where(fit.ok, fit.scale_ln, self.scale_ln[index])
            self.released[index] |= fit.ok & fit.outside
        return out
