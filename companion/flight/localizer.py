"""Live localization: every registered strategy x reference over a growing measurement history.

The same trackers as ``companion simulate`` (batch shape ``()``), fed one anchor per waypoint
arrival. A waypoint without a usable reading never enters the history.
"""

from __future__ import annotations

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
from companion.localization.strategies import line_spread_m
from companion.localization.tracker import reference_matters

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class LiveEstimate:
    """One strategy x reference after the newest anchor; ``step`` is the tracker's result,
    ``predicted_error_m`` the RMS error predicted for its fix (metres) and ``covariance_m2``
    the (east, north) covariance (2, 2, m^2) behind it: the estimator's own where it computes
    one that covers its real error (ML-CH's sandwich covariance), else the CRLB of the anchors
    its fix used, at the estimate (zeros without shadowing, NaN where singular). Both are of
    the last fix while a fix is held. ``misfit``
    is the mean squared dB residual (in sigma^2) of every reading so far at the primary's
    reported estimate (``localization.ml.misfit``, the active search's trigger reads it; None
    for the others, before the first estimate, and for an estimator that fits the channel
    itself and predicts its own error, ML-CH), over ``readings`` readings."""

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
    predicted_by: str = "crlb"
    """Where ``predicted_error_m`` comes from: ``crlb`` (a floor) or ``fit`` (the estimator's
    own covariance)."""
    outside: str | None = None
    """The compass point from the survey's centre where the estimator found the emitter
    outside the survey area (ML-CH), else None."""

    @property
    def no_fix_reason(self) -> str | None:
        """The NoFix name when the newest set had no fix."""
        return None if bool(self.step.fix.ok) else NoFix(int(self.step.fix.no_fix)).name


class LiveLocalizer:
    """Holds the history (ENU anchors, ranges) and one tracker per strategy x reference."""

    def __init__(self, strategies: tuple[str, ...], references: tuple[Reference, ...],
                 primary: tuple[str, Reference], solver: SolverOptions,
                 target_up_m: float, exponent: float = 2.0, sigma_db: float = 0.0) -> None:
        self.primary = primary
        self._exponent, self._sigma_db = exponent, sigma_db
        self._predicted: dict[tuple[str, Reference], float | None] = {}
        self._predicted_by: dict[tuple[str, Reference], str] = {}
        self._covariance: dict[tuple[str, Reference], FloatArray] = {}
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
        for key, tracker in self._trackers.items():
            if id(tracker) not in done:
                done[id(tracker)] = tracker.update(history)
            step = done[id(tracker)]
            fit = (float(misfit(history.positions_enu_m, history.ranges_m, step.estimate_enu_m,
                                self._exponent, self._sigma_db))
                   if key == self.primary and np.isfinite(step.estimate_enu_m).all()
                   and not tracker.strategy.predicts_own_error else None)
            if bool(step.fix.ok):
                (self._predicted[key], self._covariance[key],
                 self._predicted_by[key]) = self._bound(history, step, tracker)
            out.append(LiveEstimate(key[0], key[1], key == self.primary, step,
                                    self._predicted.get(key), self._covariance.get(key), fit,
                                    self.n, spread, self._predicted_by.get(key, "crlb"),
                                    tracker.strategy.outside_direction()))
        return sorted(out, key=lambda e: not e.primary)

    def _bound(self, history: History, step: TrackerStep,
               tracker: Tracker) -> tuple[float | None, FloatArray, str]:
        """The predicted error (metres) and its covariance (m^2) of a fresh fix: the
        estimator's own where it has one (ML-CH), else the CRLB of its anchors at the fix."""
        own = tracker.strategy.own_covariance_m2()
        if own is not None:
            return float(np.sqrt(np.abs(np.trace(own)))), own, "fit"
        indices = None if step.selection is None else step.selection.indices
        anchors = history.positions_enu_m if indices is None else history.positions_enu_m[
            np.asarray(indices).reshape(-1)]
        covariance = horizontal_covariance_m2(anchors, step.fix.position_enu_m, self._exponent,
                                              self._sigma_db)
        bound = float(np.sqrt(np.abs(np.trace(covariance))))
        return (bound if np.isfinite(bound) else None), covariance, "crlb"
