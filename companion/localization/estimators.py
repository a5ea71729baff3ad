"""Estimators beyond the paper's LLS strategies, registered beside them (issue 7).

* ``WLLS``: weighted LLS over every anchor so far (:mod:`companion.localization.wlls`), rows
  weighted by the inverse variance of a squared range under log-normal shadowing.
* ``ML``: maximum likelihood on the dB-domain model (:mod:`companion.localization.ml`), started
  from the better (by likelihood) of the WLLS fix and the previous ML estimate.
* ``ML-PL0``: the same with the transmit power (PL0) unknown and estimated jointly; no fix
  while the anchors lie on one line (there range scale and cross-track distance trade off).
* ``ML-CH``: robust ML with the channel unknown (:mod:`companion.localization.ml_channel`): PL0
  and the exponent fitted jointly, Huber loss at a MAD scale; started from the likeliest of
  the previous estimate, the WLLS fix and the anchor of the strongest reading. Its latest
  :class:`~companion.localization.ml_channel.ChannelFit` (fitted exponent, PL0 correction,
  sigma, the sandwich covariance live, the outside-the-survey flag) is ``fit``.
* ``HYBRID``: per waypoint, the candidate (ML, WLLS, CLS, CHLM) with the smallest predicted
  error: the CRLB of the candidate's anchors at the candidate's own estimate.

With ``SolverOptions.area`` (the survey area) they resolve a straight row of anchors to the side
inside the area and keep every estimate inside it. None depends on the SRL/DRL reference.
"""

from __future__ import annotations

import math
from dataclasses import fields
from typing import Any, ClassVar

import numpy as np
import numpy.typing as npt

from companion.localization.area import AreaBox
from companion.localization.bounds import crlb_m
from companion.localization.fix import BatchFix, NoFix, SolverOptions
from companion.localization.ml import MlProblem
from companion.localization.ml_channel import ChannelFit, ChannelProblem
from companion.localization.strategies import (
    History,
    Selection,
    SetSolver,
    Strategy,
    make_strategy,
    register,
)
from companion.localization.wlls import WeightedSums, straight_row_fix

FloatArray = npt.NDArray[np.float64]


class _EveryAnchor(Strategy):
    """Base of the estimators that use every anchor so far, with the WLLS running sums."""

    set_size = None
    uses_reference = False

    def start(self, batch_shape: tuple[int, ...], options: SolverOptions,
              target_up_m: FloatArray) -> None:
        self._options, self._target_up_m = options, target_up_m
        self._sums = WeightedSums(batch_shape, target_up_m)

    def weighted_fix(self, history: History) -> BatchFix:
        """Take in the newest anchor; the WLLS fix, or the straight-row fix while collinear."""
        self._sums.add(history.positions_enu_m[-1], history.ranges_m[..., -1])
        fix = self._sums.locate(self._options)
        collinear = fix.no_fix == NoFix.COLLINEAR
        if self._options.area is None or not collinear.any():
            return fix
        row = straight_row_fix(history.positions_enu_m, history.ranges_m, self._target_up_m,
                               self._options)
        return BatchFix(np.where(collinear[..., None], row.position_enu_m, fix.position_enu_m),
                        np.where(collinear, row.no_fix, fix.no_fix), fix.spread_m)


@register
class Wlls(_EveryAnchor):
    """WLLS: weighted LLS over every anchor so far (running sums, O(1) per anchor)."""

    name = "WLLS"

    def select(self, history: History, solve: SetSolver) -> Selection | None:
        fix = self.weighted_fix(history)
        return Selection(None, fix) if history.n >= 3 else None


@register
class MaximumLikelihood(_EveryAnchor):
    """ML: dB-domain maximum likelihood over every anchor so far, PL0 known."""

    name = "ML"

    def start(self, batch_shape: tuple[int, ...], options: SolverOptions,
              target_up_m: FloatArray) -> None:
        super().start(batch_shape, options, target_up_m)
        self.problem = MlProblem.growing(batch_shape, target_up_m)
        """Every anchor so far with its log ranges, as the solver takes them."""
        self._previous = np.full((*batch_shape, 3), np.nan)
        self.log_bias = np.zeros(batch_shape)
        """The fitted log range bias c of the newest estimate (see ``ml.pl0_correction_db``)."""

    def select(self, history: History, solve: SetSolver) -> Selection | None:
        start = self.weighted_fix(history)
        self.problem.add(history.positions_enu_m[-1], history.ranges_m[..., -1])
        if history.n < 3:
            return None
        fit = self.problem.solve((self._previous, start.position_enu_m),
                                  area=self._options.area, unknown_pl0=self.unknown_pl0)
        no_fix = fit.no_fix
        # without a start (WLLS has none, nor an earlier ML estimate) WLLS's reason stands
        no_fix = np.where((no_fix == NoFix.TOO_FEW_ANCHORS) & ~start.ok, start.no_fix, no_fix)
        if self.unknown_pl0:
            # along a straight row, range scale and cross-track distance trade off almost
            # exactly: the likelihood is too flat to report a fix
            no_fix = np.where(start.spread_m < self._options.min_anchor_spread_m,
                              NoFix.COLLINEAR, no_fix)
        ok = no_fix == NoFix.FIX
        position = np.where(ok[..., None], fit.position_enu_m, np.nan)
        self._previous = np.where(ok[..., None], position, self._previous)
        self.log_bias = fit.log_bias
        return Selection(None, BatchFix(position, no_fix.astype(np.int64), start.spread_m))


@register
class MaximumLikelihoodUnknownPl0(MaximumLikelihood):
    """ML-PL0: dB-domain maximum likelihood with the transmit power estimated jointly."""

    name = "ML-PL0"
    unknown_pl0 = True


@register
class MaximumLikelihoodChannel(_EveryAnchor):
    """ML-CH: robust dB-domain ML with PL0 and the exponent unknown, over every anchor so far.

    Each update adds the newest anchor (averaging ``SolverOptions.anchor_span_m`` metres of
    travel) and refits from the previous estimate and scale, so it costs O(anchors); live
    (batch shape ()) it also computes the sandwich covariance (O(anchors^2) pairs, compiled).
    With ``decorrelation_m`` None, dc is estimated from the residuals (the costly part) at the
    first fix and again once the anchors have grown by ``DC_REFRESH_FRACTION`` or the robust
    scale has moved by it since; between, the last estimate is used as given. No fix while the
    anchors lie on one line."""

    name = "ML-CH"
    predicts_own_error = True
    DC_REFRESH_FRACTION: ClassVar[float] = 0.1
    """dc is estimated again when the anchors or the robust scale have moved by this fraction
    since the last estimate."""

    def start(self, batch_shape: tuple[int, ...], options: SolverOptions,
              target_up_m: FloatArray) -> None:
        super().start(batch_shape, options, target_up_m)
        self._batch_shape = batch_shape
        self.problem = ChannelProblem.growing(batch_shape, target_up_m)
        self._previous = np.full((*batch_shape, 3), np.nan)
        self._scale = np.full(batch_shape, np.nan)
        self._released = np.zeros(batch_shape, dtype=bool)
        self.fit: ChannelFit | None = None
        """The newest fit (None before the third anchor)."""
        self._dc: float | None = None
        self._dc_anchors, self._dc_scale = 0, 0.0

    def select(self, history: History, solve: SetSolver) -> Selection | None:
        start = self.weighted_fix(history)
        self.problem.add(history.positions_enu_m[-1], history.ranges_m[..., -1],
                         self._options.anchor_span_m)
        if history.n < 3:
            return None
        decorrelation_m = self._decorrelation_m()
        fit = self._solve(start, decorrelation_m)
        no_fix = np.where(start.spread_m < self._options.min_anchor_spread_m, NoFix.COLLINEAR,
                          fit.no_fix)
        ok = no_fix == NoFix.FIX
        position = np.where(ok[..., None], fit.position_enu_m, np.nan)
        self._previous = np.where(ok[..., None], position, self._previous)
        self._scale = np.where(ok, fit.scale_ln, self._scale)
        self._released = self._released | (ok & fit.outside)
        self.fit = fit
        if decorrelation_m is None:
            self._keep_decorrelation(fit)
        return Selection(None, BatchFix(position, no_fix.astype(np.int64), start.spread_m))

    def _decorrelation_m(self) -> float | None:
        """The dc of this update's covariance: the mission's, the last estimate while it
        stands, or None (estimate it now)."""
        if self._options.decorrelation_m is not None or self._batch_shape:
            return self._options.decorrelation_m
        scale = self._scale.item() if self._scale.size else np.nan
        grown = self.problem.count >= (1.0 + self.DC_REFRESH_FRACTION) * self._dc_anchors
        moved = not abs(scale - self._dc_scale) <= self.DC_REFRESH_FRACTION * self._dc_scale
        return None if self._dc is None or grown or moved else self._dc

    def _keep_decorrelation(self, fit: ChannelFit) -> None:
        """Keep a live fit's newly estimated dc, its anchor count and scale."""
        if self._batch_shape or not bool(fit.ok):
            return
        dc = float(fit.decorrelation_m)
        if math.isfinite(dc):
            self._dc, self._dc_anchors, self._dc_scale = dc, self.problem.count, float(
                fit.scale_ln)

    def _solve(self, start: BatchFix, decorrelation_m: float | None) -> ChannelFit:
        """The fit of every row: inside the area, except rows that have found the emitter
        outside it once (``_released``), fitted without the area from then on: the evidence
        has overruled the prior that the emitter is in the survey, and the next anchor must
        not pull the fit back to the edge."""
        area = self._options.area

        def solve(bounded: AreaBox | None, only: npt.NDArray[np.bool_] | None) -> ChannelFit:
            return self.problem.solve((self._previous, start.position_enu_m), area=bounded,
                                      scale_starts_ln=self._scale,
                                      covariance=not self._batch_shape,
                                      decorrelation_m=decorrelation_m, only=only)

        if area is None or not self._released.any():
            return solve(area, None)
        # each row fitted once: with the area, or without it once released
        return _rows_from(self._released, solve(None, self._released),
                          solve(area, ~self._released))

    def own_covariance_m2(self) -> FloatArray | None:
        """The newest fit's sandwich covariance (live only; NaN in a batch, so None)."""
        if self.fit is None or not np.isfinite(self.fit.covariance_m2).all():
            return None
        return np.asarray(self.fit.covariance_m2)

    def tests_outside(self) -> bool:
        """With the area constraint: its edge fits are tested (ml_channel, "Outside")."""
        return self._options.area is not None

    def outside_direction(self) -> str | None:
        """The compass point from the survey's centre of the newest fit where it lies outside
        the survey: found so by the test, or fitted without the area since (live only)."""
        area = self._options.area
        fit = self.fit
        if fit is None or area is None or fit.outside.ndim or not bool(fit.ok):
            return None
        if bool(fit.outside):
            return str(fit.direction())
        if bool(self._released) and not bool(area.contains(fit.position_enu_m)):
            return str(area.compass_from_centre(fit.position_enu_m))
        return None


def _rows_from(rows: npt.NDArray[np.bool_], chosen: ChannelFit, other: ChannelFit) -> ChannelFit:
    """A batch of fits: ``chosen``'s where ``rows`` (batch) is True, ``other``'s elsewhere."""
    def pick(a: Any, b: Any) -> Any:
        mask = rows.reshape(rows.shape + (1,) * (np.ndim(a) - rows.ndim))
        return np.where(mask, a, b)

    return ChannelFit(**{f.name: pick(getattr(chosen, f.name), getattr(other, f.name))
                         for f in fields(ChannelFit)})


@register
class Hybrid(Strategy):
    """HYBRID: per waypoint, the candidate with the smallest predicted error.

    A candidate's predicted error is the CRLB of the candidate's own anchors, all evaluated at
    one point, the likeliest candidate estimate, and inflated by sqrt(L_c / L_min), where L_c is
    the negative log-likelihood of every measurement at the candidate's estimate and L_min the
    smallest over the candidates. The common point matters: a bound taken at each candidate's
    own estimate favours a wrong fix that happens to sit close to many anchors (the simulation
    showed HYBRID far worse than ML that way). The likelihood term charges a candidate for
    contradicting the readings it did not use. Both factors share the unknown scale
    (10 alpha / sigma ln 10), so the choice needs neither alpha nor sigma. A subset never has
    more information than every anchor, so HYBRID takes ML's estimate unless another candidate
    explains the readings better (ML in a worse local optimum) or ML has no fix. In a live flight
    (batch shape ()) the selection names the chosen candidate's anchors; in a batch, every
    anchor.
    """

    name = "HYBRID"
    set_size = None
    uses_reference = False
    candidates: ClassVar[tuple[str, ...]] = ("ML", "WLLS", "CLS", "CHLM")

    def start(self, batch_shape: tuple[int, ...], options: SolverOptions,
              target_up_m: FloatArray) -> None:
        self._batch_shape = batch_shape
        self._ml = MaximumLikelihood()  # the first candidate; its anchors serve every cost
        self._members = [self._ml, *(make_strategy(name) for name in self.candidates[1:])]
        for member in self._members:
            member.start(batch_shape, options, target_up_m)
        self.chosen = np.full(batch_shape, "")
        """The candidate of the newest choice ("" while none has a fix)."""

    def select(self, history: History, solve: SetSolver) -> Selection | None:
        selections = [member.select(history, solve) for member in self._members]
        if history.n < 3:
            return None
        fixes, costs, names = [], [], []
        for name, selection in zip(self.candidates, selections, strict=True):
            if selection is None:
                continue
            names.append(name)
            fix = selection.fix if selection.fix is not None else solve(
                _set_indices(selection))[0]
            fixes.append((fix, selection))
            costs.append(np.where(fix.ok, self._ml.problem.cost(fix.position_enu_m), np.inf))
        cost = np.asarray(costs)  # (C, ...)
        likeliest = np.argmin(cost, axis=0)
        at = np.nan_to_num(np.choose(likeliest[..., None], [f.position_enu_m for f, _ in fixes]))
        least = np.min(cost, axis=0)
        least = np.where(np.isfinite(least), np.maximum(least, 1e-300), 1.0)
        predicted = []
        bound_of_every_anchor = None  # ML's and WLLS's, taken once
        for (fix, selection), c in zip(fixes, cost, strict=True):
            if selection.indices is None:
                if bound_of_every_anchor is None:
                    bound_of_every_anchor = crlb_m(history.positions_enu_m, at, 2.0, 1.0)
                bound = bound_of_every_anchor
            else:
                bound = crlb_m(history.positions_enu_m[selection.indices], at, 2.0, 1.0)
            usable = fix.ok & np.isfinite(c) & np.isfinite(bound)
            predicted.append(np.where(usable, np.where(usable, bound, 1.0) * np.sqrt(
                np.where(usable, c, 0.0) / least), np.inf))
        best = np.argmin(predicted, axis=0)
        any_fix = np.isfinite(np.min(predicted, axis=0))
        self.chosen = np.where(any_fix, np.asarray(names)[best], "")
        pick = np.where(any_fix, best, 0)
        position = np.choose(pick[..., None], [f.position_enu_m for f, _ in fixes])
        no_fix = np.choose(pick, [f.no_fix for f, _ in fixes])
        spread = np.choose(pick, [f.spread_m for f, _ in fixes])
        indices = fixes[int(pick)][1].indices if not self._batch_shape else None
        return Selection(indices, BatchFix(position, no_fix, spread))


def _set_indices(selection: Selection) -> npt.NDArray[np.int64]:
    """The anchor set of a selection that names one (CLS, CHLM)."""
    if selection.indices is None:
        raise ValueError("a selection without a fix must name its anchors")
    return selection.indices
