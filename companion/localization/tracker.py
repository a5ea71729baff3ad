"""Runs one strategy with one reference rule over a growing measurement history, batched.

The same tracker serves a live flight (batch shape ``()``, one anchor per waypoint arrival), a
replayed field log and the Monte Carlo batch (batch shape (targets, trials)). Call
:meth:`Tracker.update` once per new anchor, in flight order.

The reported estimate is the newest fix; when the newest anchor set has no fix, the previous
estimate is held (``held``), as a live system keeps showing its last position. Before the first
fix there is no estimate (NaN).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from companion.localization.fix import BatchFix, NoFix, SolverOptions
from companion.localization.lls import RunningSums, locate_set
from companion.localization.reference import Reference, reference_in_set
from companion.localization.strategies import History, Selection, Strategy, gather

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]


@dataclass(frozen=True)
class TrackerStep:
    """One update: the fresh ``fix`` of the selected set, and the reported ``estimate_enu_m``.

    ``held`` (...) is True where the estimate is an earlier fix; ``selection`` names the anchors.
    """

    fix: BatchFix
    estimate_enu_m: FloatArray
    held: npt.NDArray[np.bool_]
    selection: Selection | None


class Tracker:
    """Strategy + reference rule + solver options, with the state a flight needs.

    ``target_up_m`` is the known target altitude (ENU up, metres), scalar or broadcastable to the
    batch shape. LLS-CUM keeps running sums (:class:`AnchorSums`) and a running reference, so
    its update costs the same at N = 10 and N = 10,000.
    """

    def __init__(
        self,
        strategy: Strategy,
        reference: Reference,
        options: SolverOptions,
        batch_shape: tuple[int, ...] = (),
        target_up_m: npt.ArrayLike = 0.0,
    ) -> None:
        self.strategy = strategy
        self.reference = reference
        self.options = options
        self.batch_shape = batch_shape
        self.target_up_m = np.broadcast_to(np.asarray(target_up_m, dtype=float), batch_shape)
        strategy.start(batch_shape, options, self.target_up_m)
        self._estimate = np.full((*batch_shape, 3), np.nan)
        self._n = 0
        self._sums = RunningSums(batch_shape, self.target_up_m)
        self._ref_index = np.full(batch_shape, -1, dtype=np.int64)
        self._ref_range = np.full(batch_shape, np.inf)

    def update(self, history: History) -> TrackerStep:
        """Take in anchor ``history.n - 1`` and return the estimate with every anchor so far."""
        if history.n != self._n + 1:
            raise ValueError(f"update expects anchor {self._n}, got a history of {history.n}")
        self._n = history.n
        self._accumulate(history)
        selection = self.strategy.select(history, lambda idx: self._solve_set(history, idx, True))
        if selection is None:
            fix = _no_fix(self.batch_shape, NoFix.TOO_FEW_ANCHORS)
        elif selection.fix is not None:
            fix = selection.fix
        elif selection.indices is None:
            fix = self._solve_cumulative(history)
        else:
            fix, _ = self._solve_set(history, selection.indices, False)
        held = ~fix.ok
        self._estimate = np.where(held[..., None], self._estimate, fix.position_enu_m)
        return TrackerStep(fix, self._estimate.copy(), held, selection)

    def _solve_set(
        self, history: History, indices: IntArray, with_residual: bool
    ) -> tuple[BatchFix, FloatArray]:
        """Eq. (8) on the anchors ``indices`` (S,) or (..., S), and their residual (eq. 10)."""
        anchors = history.positions_enu_m[indices]
        if indices.ndim == 1:
            ranges = history.ranges_m[..., indices]
        else:
            ranges = gather(history.ranges_m, indices)
        rule = self.reference if reference_matters(self.strategy, self.options) else "SRL"
        ref = reference_in_set(indices, ranges, rule)
        fix, residual = locate_set(anchors, ranges, ref, self.target_up_m, self.options,
                                   with_residual)
        return fix, np.full(fix.no_fix.shape, np.inf) if residual is None else residual

    def _accumulate(self, history: History) -> None:
        """Running sums and running reference of every anchor so far (only LLS-CUM needs them)."""
        if not self.strategy.cumulative:
            return
        newest = history.n - 1
        r_new = history.ranges_m[..., newest]
        self._sums.add(history.positions_enu_m[newest], r_new)
        has_reading = ~np.isnan(r_new)
        if self.reference == "SRL":
            take = has_reading & (self._ref_index < 0)
        else:
            take = has_reading & (r_new < self._ref_range)
        self._ref_index = np.where(take, newest, self._ref_index)
        self._ref_range = np.where(take, r_new, self._ref_range)

    def _solve_cumulative(self, history: History) -> BatchFix:
        """Eq. (8) over every anchor so far, from the running sums."""
        has_ref = self._ref_index >= 0
        ref_enu = history.positions_enu_m[np.where(has_ref, self._ref_index, 0)]
        ref_range = np.where(has_ref, self._ref_range, 0.0)
        return self._sums.locate(ref_enu, ref_range, self.options)


def reference_matters(strategy: Strategy, options: SolverOptions) -> bool:
    """Whether SRL and DRL can give different estimates for ``strategy``.

    Three anchors make the horizontal system exactly determined: every reference gives the same
    solution. Only larger sets, and the min-norm fallback (taken about the reference), differ;
    estimators without a reference row (WLLS, ML) never do.
    """
    if not strategy.uses_reference:
        return False
    return strategy.set_size != 3 or options.degenerate != "no_fix"


def _no_fix(batch_shape: tuple[int, ...], reason: NoFix) -> BatchFix:
    """A batch of no-fix results with one reason."""
    return BatchFix(
        np.full((*batch_shape, 3), np.nan),
        np.full(batch_shape, int(reason), dtype=np.int64),
        np.zeros(batch_shape),
    )
