"""Anchor-selection strategies of Section III, registered by name.

A strategy looks at the measurement history (anchor positions flown so far, measured ranges per
batch element) and names the anchor set for the newest estimate. It never knows whether it runs
live, in a Monte Carlo batch or on a replayed log. Indices are 0-based positions in the history
(the paper's index i is ours + 1). Sets are in ascending order except CLS's, closest first; the
order matters only for DRL's tie-break (the first of equally close anchors wins). An index of -1
is a slot with no anchor (CLS before three readings arrived): its fix is void.

Decisions where the paper is silent (see docs/localization.md):

* CON, CON-I, CON-II: R_N of eq. (10) is the relative residual of the set ending at the newest
  anchor and R_(N-1) that of the set ending one anchor earlier; the newer set wins ties. A set
  without a fix has R = +inf. With three anchors the horizontal system is exactly determined, so
  both residuals are 0 whenever both sets have a fix, and the switch only moves to the older set
  when the newer one has none (or, with ``degenerate="min_norm"``, when it fits worse).
* FML: round() is half away from zero, as in MATLAB.
* FMLM: m ranges over the anchors strictly between the first and the newest; ties take the
  earliest. The paper's table lists |v| = 3-5 for FMLM, but eq. (12a) defines three anchors.
* CHLM: the convex hull is of the horizontal trajectory. While the trajectory is collinear (its
  spread below ``min_anchor_spread_m``) CHLM is FML. When the hull has more than five vertices,
  the vertex whose removal loses the least hull area is dropped until five remain
  (Visvalingam-Whyatt), which keeps the set's enclosed area as large as possible.
* CLS: the three smallest measured ranges; missing readings are never chosen; ties go to the
  earlier anchor.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass
from typing import ClassVar

import numpy as np
import numpy.typing as npt
from scipy.spatial import ConvexHull

from companion.localization.fix import BatchFix, SolverOptions

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]


@dataclass(frozen=True)
class History:
    """Measurements so far: ``positions_enu_m`` (n, 3) shared by the batch, ``ranges_m`` (..., n).

    A NaN range is a waypoint without a reading.
    """

    positions_enu_m: FloatArray
    ranges_m: FloatArray

    @property
    def n(self) -> int:
        """Number of anchors flown so far."""
        return int(self.positions_enu_m.shape[0])


@dataclass(frozen=True)
class Selection:
    """The anchors of one estimate: ``indices`` (S,) shared or (..., S) per batch element.

    ``indices is None`` means every anchor so far (LLS-CUM, solved from running sums). ``fix`` is
    set when the strategy already solved the chosen set (CON's residual switch does).
    """

    indices: IntArray | None
    fix: BatchFix | None = None


SetSolver = Callable[[IntArray], tuple[BatchFix, FloatArray]]
"""Solves a candidate set (indices (S,) or (..., S)) with the tracker's reference rule and options,
returning the fix and its relative residual (eq. 10)."""


class Strategy(ABC):
    """One anchor-selection rule. Subclasses set ``name`` and are registered with @register."""

    name: ClassVar[str]
    cumulative: ClassVar[bool] = False
    """True when the strategy selects every anchor so far (solved from running sums)."""
    set_size: ClassVar[int | None] = 3
    """Anchors in every set, or None when it varies."""

    uses_reference: ClassVar[bool] = True
    """False when the estimate does not depend on the linearisation reference (SRL = DRL)."""
    unknown_pl0: ClassVar[bool] = False
    """True when the estimator treats the transmit power (PL0) as unknown (ML-PL0): the
    posterior of :mod:`~companion.localization.uncertainty` then integrates it out."""
    predicts_own_error: ClassVar[bool] = False
    """True when the estimator judges its fix against its own fitted channel and predicts its
    own error (:meth:`own_covariance_m2`), so the assumed model's misfit does not apply."""

    def start(self, batch_shape: tuple[int, ...], options: SolverOptions,  # noqa: B027
              target_up_m: FloatArray) -> None:
        """Reset any state before a new flight (``batch_shape`` of the ranges, without n;
        ``target_up_m`` the known target altitude, broadcast to it)."""

    @abstractmethod
    def select(self, history: History, solve: SetSolver) -> Selection | None:
        """The set for the newest estimate, or None while there are too few anchors."""

    def own_covariance_m2(self) -> FloatArray | None:
        """The (east, north) covariance (m^2, (..., 2, 2)) this estimator predicts for its
        newest fix, where it computes one that covers its real error (ML-CH's sandwich), else
        None: the live loop then uses the CRLB of the fix's anchors."""
        return None

    def outside_direction(self) -> str | None:
        """The compass point (N, NE, ...) from the survey's centre where the newest fix lies
        outside the survey area, for an estimator that tests it (ML-CH; live only), else
        None."""
        return None

    def tests_outside(self) -> bool:
        """Whether this estimator tests an edge fit for an emitter outside the survey (ML-CH
        with the area constraint): then its test, not the region's shape, says outside."""
        return False


STRATEGIES: dict[str, type[Strategy]] = {}


def register(cls: type[Strategy]) -> type[Strategy]:
    """Class decorator adding a strategy to :data:`STRATEGIES`; a duplicate name is an error."""
    if cls.name in STRATEGIES:
        raise ValueError(f"strategy {cls.name!r} is registered twice")
    STRATEGIES[cls.name] = cls
    return cls


def make_strategy(name: str) -> Strategy:
    """A fresh instance of the strategy registered as ``name`` (KeyError if unknown)."""
    return STRATEGIES[name]()


class _Consecutive(Strategy):
    """LLS-CON family: three anchors ``gap`` apart ending at the newest or the one before.

    The older candidate at anchor N is the newer candidate at N - 1, so its fix and residual
    are kept from the previous step instead of being solved again.
    """

    gap: ClassVar[int]

    def start(self, batch_shape: tuple[int, ...], options: SolverOptions,
              target_up_m: FloatArray) -> None:
        self._previous: tuple[BatchFix, FloatArray] | None = None

    def select(self, history: History, solve: SetSolver) -> Selection | None:
        newest = history.n - 1
        newer = newest - self.gap * np.arange(2, -1, -1, dtype=np.int64)
        if newer[0] < 0:
            return None
        fix_new, r_new = solve(newer)
        previous, self._previous = self._previous, (fix_new, r_new)
        if previous is None:
            return Selection(newer, fix_new)
        fix_old, r_old = previous
        # eq. (10): keep the newest set if R_N <= R_(N-1) (ties, 1e-12, keep the newest)
        keep_new = r_new <= r_old + 1e-12
        indices = np.where(keep_new[..., None], newer, newer - 1)
        fix = BatchFix(
            np.where(keep_new[..., None], fix_new.position_enu_m, fix_old.position_enu_m),
            np.where(keep_new, fix_new.no_fix, fix_old.no_fix),
            np.where(keep_new, fix_new.spread_m, fix_old.spread_m),
        )
        return Selection(indices, fix)


@register
class Con(_Consecutive):
    """LLS-CON: {N, N-1, N-2} or {N-1, N-2, N-3} by the residual switch (eq. 10)."""

    name = "CON"
    gap = 1


@register
class ConI(_Consecutive):
    """LLS-CON-I: {N, N-2, N-4} or {N-1, N-3, N-5} by the residual switch (eq. 10)."""

    name = "CON-I"
    gap = 2


@register
class ConII(_Consecutive):
    """LLS-CON-II: {N, N-3, N-6} or {N-1, N-4, N-7} by the residual switch (eq. 10)."""

    name = "CON-II"
    gap = 3


@register
class Cum(Strategy):
    """LLS-CUM: every anchor {1, ..., N}, solved from running sums in O(1) per anchor."""

    name = "CUM"
    cumulative = True
    set_size = None

    def select(self, history: History, solve: SetSolver) -> Selection | None:
        return Selection(None) if history.n >= 3 else None


def fml_indices(n: int) -> IntArray:
    """LLS-FML: {1, round((N + 1) / 2), N} as 0-based indices, round half away from zero."""
    return np.array([0, math.floor((n + 1) / 2 + 0.5) - 1, n - 1], dtype=np.int64)


@register
class Fml(Strategy):
    """LLS-FML: the first, middle and newest anchors."""

    name = "FML"

    def select(self, history: History, solve: SetSolver) -> Selection | None:
        return Selection(fml_indices(history.n)) if history.n >= 3 else None


@register
class Fmlm(Strategy):
    """LLS-FMLM: {1, m, N} with m = argmax (d_1m + d_mN), eq. (12a), 3D anchor distances."""

    name = "FMLM"

    def select(self, history: History, solve: SetSolver) -> Selection | None:
        n = history.n
        if n < 3:
            return None
        p = history.positions_enu_m
        middle = p[1 : n - 1]
        total = np.linalg.norm(middle - p[0], axis=1) + np.linalg.norm(middle - p[n - 1], axis=1)
        m = 1 + int(np.argmax(total))  # eq. (12a)
        return Selection(np.array([0, m, n - 1], dtype=np.int64))


@register
class Chlm(Strategy):
    """LLS-CHLM: 3 to 5 vertices of the convex hull of the flown (horizontal) trajectory."""

    name = "CHLM"
    set_size = None
    max_vertices: ClassVar[int] = 5

    def start(self, batch_shape: tuple[int, ...], options: SolverOptions,
              target_up_m: FloatArray) -> None:
        self._candidates = np.zeros(0, dtype=np.int64)
        self._min_spread_m = options.min_anchor_spread_m

    def select(self, history: History, solve: SetSolver) -> Selection | None:
        n = history.n
        if n < 3:
            self._candidates = np.arange(n, dtype=np.int64)
            return None
        # The hull of the trajectory is the hull of the previous hull's points and the newest.
        points = np.append(self._candidates, n - 1)
        xy = history.positions_enu_m[points, :2]
        if line_spread_m(xy) < self._min_spread_m:
            self._candidates = points
            return Selection(fml_indices(n))
        hull = points[ConvexHull(xy).vertices]  # counter-clockwise order
        self._candidates = np.sort(hull)
        chosen = _drop_least_area(hull, history.positions_enu_m[:, :2], self.max_vertices)
        return Selection(np.sort(chosen))


@register
class Cls(Strategy):
    """LLS-CLS: the three anchors with the smallest measured ranges, closest first."""

    name = "CLS"

    def start(self, batch_shape: tuple[int, ...], options: SolverOptions,
              target_up_m: FloatArray) -> None:
        self._closest = np.full((3, *batch_shape), -1, dtype=np.int64)
        self._ranges = np.full((3, *batch_shape), np.inf)

    def select(self, history: History, solve: SetSolver) -> Selection | None:
        newest = history.n - 1
        r = history.ranges_m[..., newest]
        idx, rng = self._closest, self._ranges
        # insert the newest into the sorted triple; NaN compares False and is never inserted,
        # and a tie keeps the earlier anchor first
        slot = np.where(
            r < rng[0], 0, np.where(r < rng[1], 1, np.where(r < rng[2], 2, 3)))
        self._closest = np.stack([
            np.where(slot == 0, newest, idx[0]),
            np.where(slot == 0, idx[0], np.where(slot == 1, newest, idx[1])),
            np.where(slot <= 1, idx[1], np.where(slot == 2, newest, idx[2])),
        ])
        self._ranges = np.stack([
            np.where(slot == 0, r, rng[0]),
            np.where(slot == 0, rng[0], np.where(slot == 1, r, rng[1])),
            np.where(slot <= 1, rng[1], np.where(slot == 2, r, rng[2])),
        ])
        if history.n < 3:
            return None
        return Selection(np.moveaxis(self._closest, 0, -1))


def gather(values: FloatArray, indices: IntArray) -> FloatArray:
    """``values[..., indices]`` per batch element: ``values`` (..., n), ``indices`` (..., S).

    A negative index reads NaN (no anchor in that slot).
    """
    out = np.take_along_axis(values, np.maximum(indices, 0), axis=-1)
    return np.where(indices >= 0, out, np.nan)


def line_spread_m(xy: FloatArray) -> float:
    """RMS distance (metres) of points from their best-fit line: sqrt(lambda_min of scatter / n)."""
    centred = xy - xy.mean(axis=0)
    eig = np.linalg.eigvalsh(centred.T @ centred)
    return math.sqrt(max(float(eig[0]), 0.0) / len(xy))


def _drop_least_area(hull: IntArray, xy: FloatArray, keep: int) -> IntArray:
    """Remove hull vertices (in hull order) losing the least area until ``keep`` remain."""
    ring = list(hull)
    while len(ring) > keep:
        pts = xy[ring]
        prev, nxt = np.roll(pts, 1, axis=0), np.roll(pts, -1, axis=0)
        area = 0.5 * np.abs(
            (pts[:, 0] - prev[:, 0]) * (nxt[:, 1] - prev[:, 1])
            - (nxt[:, 0] - prev[:, 0]) * (pts[:, 1] - prev[:, 1])
        )
        del ring[int(np.argmin(area))]
    return np.array(ring, dtype=np.int64)


PAPER_STRATEGIES: tuple[str, ...] = tuple(STRATEGIES)
"""The paper's eight strategies (Section III), registered above; the estimators beyond the
paper register after them (:mod:`companion.localization.estimators`)."""
