"""Live localization: every registered strategy x reference over a growing measurement history.

The same trackers as ``companion simulate`` (batch shape ``()``), fed one anchor per waypoint
arrival. A waypoint without a usable reading never enters the history.
"""

from __future__ import annotations

from concurrent.futures import Executor
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from companion.localization import (
    History,
    NoFix,
    Reference,
    SolverOptions,
    Tracker,
    TrackerStep,
    make_strategy,
)
from companion.localization.bounds import horizontal_covariance_m2
from companion.localization.ml import misfit
from companion.localization.plausible_region import BOUNDED, Region, RegionCall, SurveyDomain
from companion.localization.strategies import line_spread_m
from companion.localization.tracker import reference_matters
from companion.localization.uncertainty import (
    ErrorModel,
    PredictedError,
    error_model,
    own_error,
    shared_predicted_error,
)

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class LiveEstimate:
    """One strategy x reference after the newest anchor; ``step`` is the tracker's result,
    ``predicted_error_m`` the RMS error predicted for its estimate (metres), ``covariance_m2``
    the (east, north) matrix (2, 2, m^2) behind it and ``radius95_m`` the radius (metres) of
    the circle about the estimate that holds the emitter with probability 0.95: the
    estimator's own covariance where it computes one that covers its real error (ML-CH's
    sandwich; the radius of the circle holding 95 % of its normal), else the posterior of
    every reading so far about the estimate (``localization.uncertainty``: its mean-square
    error matrix and its 95 % quantile of distance; zeros without shadowing; none while the
    anchors lie on one line), recomputed for a held estimate too (ML-CH's: of its last
    fix). ``crlb_m`` is the CRLB of the anchors its last fix used, at that fix (metres): a
    floor, never the error bar. ``misfit`` is the mean squared dB residual (in sigma^2) of
    every reading so far at the primary's reported estimate (``localization.ml.misfit``, the
    active search's trigger reads it; None for the others, before the first estimate, and for
    an estimator that fits the channel itself and predicts its own error, ML-CH), over
    ``readings`` readings."""

    strategy: str
    reference: Reference
    primary: bool
    step: TrackerStep
    predicted_error_m: float | None
    covariance_m2: FloatArray | None = None
    misfit: float | None = None
    readings: int = 0
    anchor_spread_m: float = 0.0
    """Spread of every anchor so far about their best-fit line (metres; 0 on one line)."""
    predicted_by: str = "posterior"
    """Where ``predicted_error_m`` comes from: ``posterior`` (every reading's posterior about
    the estimate) or ``fit`` (the estimator's own covariance)."""
    radius95_m: float | None = None
    crlb_m: float | None = None
    region: Region = "bounded"
    """The 95 % region called against the survey's domain
    (:mod:`~companion.localization.plausible_region`): ``bounded``, ``outside``,
    ``unbounded`` or ``implausible``; only a region that stands keeps ``radius95_m`` and
    ``covariance_m2``."""
    towards: str | None = None
    """Where a region that is not bounded runs out (compass point), else None."""
    beyond_m: float | None = None
    """For ``outside``: the least distance beyond the survey's edge the region allows (m)."""

    @property
    def outside(self) -> str | None:
        """The compass point where the emitter is outside the survey (``region`` outside),
        else None."""
        return self.towards if self.region == "outside" else None

    @property
    def region_call(self) -> RegionCall:
        """``region``, ``towards`` and ``beyond_m`` as one call."""
        return RegionCall(self.region, self.towards, self.beyond_m,
                          keeps_radius=self.radius95_m is not None)

    @property
    def no_fix_reason(self) -> str | None:
        """The NoFix name when the newest set had no fix."""
        return None if bool(self.step.fix.ok) else NoFix(int(self.step.fix.no_fix)).name


class LiveLocalizer:
    """Holds the history (ENU anchors, ranges) and one tracker per strategy x reference."""

    def __init__(self, strategies: tuple[str, ...], references: tuple[Reference, ...],
                 primary: tuple[str, Reference], solver: SolverOptions,
                 target_up_m: float, exponent: float = 2.0, sigma_db: float = 0.0,
                 domain: SurveyDomain | None = None, executor: Executor | None = None) -> None:
        """``executor``: where the posteriors of different error models run side by side (a
        thread pool: their kernels release the GIL), or None, one after the other (a live
        flight's estimator process, which leaves the other core to telemetry)."""
        self.primary = primary
        self._executor = executor
        self._domain = domain
        self._exponent, self._sigma_db = exponent, sigma_db
        self._solver = solver
        self._predicted: dict[tuple[str, Reference], _Predicted] = {}
        self._crlb: dict[tuple[str, Reference], float | None] = {}
        # a strategy whose estimate does not depend on the reference runs once for both
        self._trackers: dict[tuple[str, Reference], Tracker] = {}
        for s in strategies:
            shared: Tracker | None = None
            for r in references:
                tracker = shared or Tracker(make_strategy(s), r, solver, (), target_up_m)
                if not reference_matters(tracker.strategy, solver):
                    shared = tracker
                self._trackers[(s, r)] = tracker
        self._positions = np.zeros((64, 3))
        self._ranges = np.zeros(64)
        self.n = 0

    def add(self, position_enu_m: tuple[float, float, float],
            range_m: float) -> list[LiveEstimate]:
        """Take in one anchor and return every tracker's estimate (primary first)."""
        if self.n == len(self._ranges):
            self._positions = np.concatenate([self._positions, np.zeros_like(self._positions)])
            self._ranges = np.concatenate([self._ranges, np.zeros_like(self._ranges)])
        self._positions[self.n] = position_enu_m
        self._ranges[self.n] = range_m
        self.n += 1
        history = History(self._positions[: self.n], self._ranges[: self.n])
        out = []
        spread = line_spread_m(history.positions_enu_m[:, :2]) if self.n >= 2 else 0.0
        done: dict[int, TrackerStep] = {}
        for tracker in self._trackers.values():
            if id(tracker) not in done:
                done[id(tracker)] = tracker.update(history)
        predicted = self._predict_all(history, done)
        for key, tracker in self._trackers.items():
            step = done[id(tracker)]
            fit = (float(misfit(history.positions_enu_m, history.ranges_m, step.estimate_enu_m,
                                self._exponent, self._sigma_db))
                   if key == self.primary and np.isfinite(step.estimate_enu_m).all()
                   and not tracker.strategy.predicts_own_error else None)
            if bool(step.fix.ok):
                self._crlb[key] = self._floor(history, step)
            if predicted.get(id(tracker)) is not None:
                self._predicted[key] = predicted[id(tracker)]  # type: ignore[assignment]
            honest = self._predicted.get(key)
            cov = None if honest is None else honest.covariance_m2
            radius = None if honest is None else honest.radius95_m
            called = tracker.strategy.outside_direction()
            region = BOUNDED if self._domain is None else self._domain.call(
                step.estimate_enu_m, cov, radius, called, tracker.strategy.tests_outside())
            out.append(LiveEstimate(
                key[0], key[1], key == self.primary, step,
                None if honest is None else honest.rms_m,
                cov if region.keeps_radius else None, fit, self.n, spread,
                "posterior" if honest is None else honest.by,
                radius if region.keeps_radius else None, self._crlb.get(key),
                region.region, region.towards, region.beyond_m))
        return sorted(out, key=lambda e: not e.primary)

    def _predict_all(self, history: History,
                     steps: dict[int, TrackerStep]) -> dict[int, _Predicted | None]:
        """The honest error of every tracker's estimate (by tracker id; None keeps the last
        one): the estimator's own covariance at a fresh fix where it computes one (ML-CH),
        else the posterior of every reading so far about the (fresh or held) estimate, one
        posterior per error model shared by the trackers that assume it."""
        out: dict[int, _Predicted | None] = {}
        groups: dict[ErrorModel, list[int]] = {}
        trackers = {id(t): t for t in self._trackers.values()}
        for tid, tracker in trackers.items():
            step = steps[tid]
            if tracker.strategy.predicts_own_error:
                own = tracker.strategy.own_covariance_m2() if bool(step.fix.ok) else None
                stated = None if own is None else own_error(own)
                out[tid] = None if stated is None else _Predicted(
                    float(stated.rms_m), stated.covariance_m2, float(stated.radius95_m), "fit")
            elif np.isfinite(step.estimate_enu_m).all():
                model = error_model(self._exponent, self._sigma_db, tracker.strategy)
                groups.setdefault(model, []).append(tid)
        def posterior(model: ErrorModel) -> PredictedError:
            estimates = np.array([steps[tid].estimate_enu_m for tid in groups[model]])
            return shared_predicted_error(history, estimates, self._solver, model)

        errors = (self._executor.map(posterior, groups) if self._executor is not None
                  and len(groups) > 1 else map(posterior, groups))
        for ids, error in zip(groups.values(), errors, strict=True):
            for row, tid in enumerate(ids):
                finite = bool(np.isfinite(error.radius95_m[row]))
                out[tid] = None if not finite else _Predicted(
                    float(error.rms_m[row]), error.covariance_m2[row],
                    float(error.radius95_m[row]), "posterior")
        return out

    def _floor(self, history: History, step: TrackerStep) -> float | None:
        """The CRLB (metres) of a fresh fix's anchors at the fix: the floor shown as ``crlb``."""
        indices = None if step.selection is None else step.selection.indices
        anchors = history.positions_enu_m if indices is None else history.positions_enu_m[
            np.asarray(indices).reshape(-1)]
        covariance = horizontal_covariance_m2(anchors, step.fix.position_enu_m, self._exponent,
                                              self._sigma_db)
        bound = float(np.sqrt(np.abs(np.trace(covariance))))
        return bound if np.isfinite(bound) else None


@dataclass(frozen=True)
class _Predicted:
    """One estimate's honest error: RMS (metres), its (2, 2) matrix (m^2), the 95 % radius
    (metres) and where it comes from (``posterior`` or ``fit``)."""

    rms_m: float
    covariance_m2: FloatArray
    radius95_m: float
    by: str
