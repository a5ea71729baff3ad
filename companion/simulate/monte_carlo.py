"""Monte Carlo evaluation of the strategies over targets x trials: the paper's Section IV.

Every trial flies the planned waypoints; at each waypoint an RSSI is read from the simulated
world (:mod:`companion.world`: eq. 1 with the true parameters, the antenna, the shadowing, the
dropouts), inverted to a distance with the model the estimators assume, and every strategy x
reference tracker takes the new anchor. With continuous sampling (``SimulationSpec.sampling``,
:mod:`~companion.simulate.sampling`) the readings are taken along the path instead and each bin
of ``bin_m`` metres of travel is the anchor. Each trial is its own realisation of the world. Work is
batched over (targets, trials) and split into chunks of targets that run in worker processes
(:mod:`~companion.simulate.pool`).
Each target draws its world from its own key (seed, stream, target index), so results do not
depend on chunking or the number of workers.

A reading lost (below the receiver's sensitivity, or a dropout) is missing (NaN distance): an
anchor set that needs it has no fix (the estimate is held), and LLS-CUM leaves it out of its sums.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from companion.channel import PathLossModel
from companion.localization import (
    History,
    Reference,
    SolverOptions,
    Tracker,
    make_strategy,
)
from companion.localization.bounds import prefix_crlb_m
from companion.localization.metrics import rmse_m
from companion.localization.tracker import reference_matters
from companion.mission import flight_distance_m
from companion.simulate.channel_bound import anchor_correlation, prefix_channel_crlb_m
from companion.simulate.pool import run_chunks
from companion.simulate.sampling import PathSampling
from companion.world import SimulatedWorld, WorldDraw

FloatArray = npt.NDArray[np.float64]
Key = tuple[str, Reference]

TARGETS_PER_CHUNK = 8
"""Targets a chunk holds at least, unless that would leave a worker without a chunk."""
ROWS_PER_CHUNK = 1600
"""Target x trial rows a chunk holds at least when the trials are few (8 targets at 200
trials): a chunk's fixed cost is its trackers' per-waypoint updates, whatever its rows, so
``--trials 5`` in chunks of 8 targets paid that 17 times over for the paper's grid."""
MIN_ROWS_FOR_WORKERS = 3200
"""Below this many target x trial rows in all the experiments, ``companion simulate`` runs them
in its own process (:func:`simulation_workers`): a spawned worker takes about 2 s to start
(imports, numba's kernels), more than it saves (the paper's grid: one process is faster up to
about 30 trials, two from 50)."""


@dataclass(frozen=True, kw_only=True)
class SimulationSpec:
    """One Monte Carlo experiment: waypoints (N, 3) and targets (T, 3) in ENU metres; the
    readings come from ``world``, the estimators convert them with ``channel``, the model they
    assume. ``sampling`` (None: one reading per waypoint) reads along the path and bins."""

    waypoints_enu_m: FloatArray
    targets_enu_m: FloatArray
    channel: PathLossModel
    world: SimulatedWorld
    trials: int
    strategies: tuple[str, ...]
    references: tuple[Reference, ...]
    solver: SolverOptions
    seed: int
    stream: int = 0
    sampling: PathSampling | None = None

    @property
    def anchors_enu_m(self) -> FloatArray:
        """The anchors the trackers take (N, 3), ENU metres: the waypoints, or the bins."""
        return self.waypoints_enu_m if self.sampling is None else self.sampling.bins_enu_m

    @property
    def distance_m(self) -> FloatArray:
        """Flight distance at each anchor (N,), metres: at each waypoint along the planned
        legs, or the travel at each bin's close (its last reading)."""
        if self.sampling is None:
            return flight_distance_m(self.waypoints_enu_m)
        return self.sampling.close_m

    @property
    def keys(self) -> list[Key]:
        """Every (strategy, reference) pair evaluated."""
        return [(s, r) for s in self.strategies for r in self.references]

    @property
    def tracked_keys(self) -> list[Key]:
        """The pairs whose tracker runs: a strategy whose estimate does not depend on the
        reference (three-anchor sets, the estimators beyond the paper) runs under its first
        reference only, and the others reuse that result."""
        return [(s, r) for s in self.strategies for i, r in enumerate(self.references)
                if i == 0 or reference_matters(make_strategy(s), self.solver)]


@dataclass(frozen=True)
class StrategyCurves:
    """Per-target curves over the flight (T, N): the RMSE over the trials that have an estimate
    and the fraction of trials that have one; and the fraction of estimates without a fresh fix
    (from the third waypoint on, over targets and trials)."""

    rmse_m: FloatArray
    coverage: FloatArray
    no_fix_fraction: float


@dataclass(frozen=True)
class SimulationResult:
    """Curves of every (strategy, reference) of a :class:`SimulationSpec`, and the horizontal
    CRLB of every flown prefix at every target (T, N), the yardstick any estimator meets."""

    spec: SimulationSpec
    distance_m: FloatArray
    curves: dict[Key, StrategyCurves]
    crlb_m: FloatArray
    missing_readings: int = 0


@dataclass
class _ChunkSums:
    """Sums a chunk of targets contributes: squared errors and estimate counts (t, N)."""

    squared_error_m2: dict[Key, FloatArray] = field(default_factory=dict)
    estimates: dict[Key, npt.NDArray[np.int64]] = field(default_factory=dict)
    no_fix: dict[Key, int] = field(default_factory=dict)
    missing_readings: int = 0


def world_draw(spec: SimulationSpec, target_index: int, reads: int | None = None) -> WorldDraw:
    """The trials' worlds around one target, keyed (seed, stream, target); ``reads`` labels a
    further set of readings of the same worlds (the active search's pattern is 1), whose
    independent draws are keyed (seed, stream, target, reads)."""
    key = (spec.seed, spec.stream, target_index)
    return spec.world.draw(spec.targets_enu_m[target_index], field_key=key,
                           reads_key=key if reads is None else (*key, reads),
                           batch=(spec.trials,))


def draw_ranges_m(spec: SimulationSpec, target_index: int) -> FloatArray:
    """Measured distances (trials, N), metres, for one target: the world's RSSI at each waypoint,
    inverted with the assumed eq. (1); with ``spec.sampling``, each bin's geometric-mean range
    of the readings along the path."""
    draw = world_draw(spec, target_index)
    if spec.sampling is not None:
        return spec.sampling.read_bins_m(draw, spec.channel)
    return spec.channel.distance_m(draw.rssi_dbm(spec.waypoints_enu_m))


def _simulate_chunk(spec: SimulationSpec, targets: list[int]) -> _ChunkSums:
    """Run every tracker over ``targets`` x trials."""
    ranges = np.stack([draw_ranges_m(spec, t) for t in targets])  # (t, trials, N)
    truth = spec.targets_enu_m[targets][:, None, :]
    anchors = spec.anchors_enu_m
    n_wp = len(anchors)
    sums = _ChunkSums(missing_readings=int(np.isnan(ranges).sum()))
    tracked = spec.tracked_keys
    for key in spec.keys:
        if key not in tracked:
            # the same estimator under either reference: reuse the first reference's result
            shared = (key[0], spec.references[0])
            sums.squared_error_m2[key] = sums.squared_error_m2[shared]
            sums.estimates[key] = sums.estimates[shared]
            sums.no_fix[key] = sums.no_fix[shared]
            continue
        tracker = Tracker(make_strategy(key[0]), key[1], spec.solver, ranges.shape[:2],
                          spec.targets_enu_m[targets][:, None, 2])
        sq = np.zeros((len(targets), n_wp))
        count = np.zeros((len(targets), n_wp), dtype=np.int64)
        no_fix = 0
        for n in range(1, n_wp + 1):
            step = tracker.update(History(anchors[:n], ranges[..., :n]))
            offset = step.estimate_enu_m - truth
            err_sq = offset[..., 0] ** 2 + offset[..., 1] ** 2 + offset[..., 2] ** 2
            has = ~np.isnan(err_sq)
            sq[:, n - 1] = np.where(has, err_sq, 0.0).sum(axis=-1)
            count[:, n - 1] = has.sum(axis=-1)
            if n >= 3:
                no_fix += int(np.count_nonzero(step.fix.no_fix))
        sums.squared_error_m2[key], sums.estimates[key], sums.no_fix[key] = sq, count, no_fix
    return sums


def target_chunks(n_targets: int, trials: int = 0, workers: int = 1) -> list[list[int]]:
    """Target indices in the chunks that run as one task each: ``TARGETS_PER_CHUNK``, or with
    ``trials`` given enough targets for ``ROWS_PER_CHUNK`` rows, but never so many that one of
    ``workers`` is left without a chunk."""
    size = max(TARGETS_PER_CHUNK, ROWS_PER_CHUNK // trials) if trials > 0 else TARGETS_PER_CHUNK
    size = max(1, min(size, math.ceil(n_targets / max(workers, 1))))
    return [list(range(i, min(i + size, n_targets))) for i in range(0, n_targets, size)]


class _Totals:
    """One experiment's sums over its chunks, and the result they make."""

    def __init__(self, spec: SimulationSpec) -> None:
        self.spec = spec
        n_targets, n_wp = len(spec.targets_enu_m), len(spec.anchors_enu_m)
        self.squared = {k: np.zeros((n_targets, n_wp)) for k in spec.keys}
        self.estimates = {k: np.zeros((n_targets, n_wp), dtype=np.int64) for k in spec.keys}
        self.no_fix = dict.fromkeys(spec.keys, 0)
        self.missing = 0

    def add(self, targets: list[int], part: _ChunkSums) -> None:
        self.missing += part.missing_readings
        for k in self.spec.keys:
            self.squared[k][targets] = part.squared_error_m2[k]
            self.estimates[k][targets] = part.estimates[k]
            self.no_fix[k] += part.no_fix[k]

    def result(self) -> SimulationResult:
        spec = self.spec
        n_targets, n_wp = len(spec.targets_enu_m), len(spec.anchors_enu_m)
        steps = n_targets * spec.trials * max(n_wp - 2, 0)
        curves = {
            k: StrategyCurves(
                rmse_m=rmse_m(self.squared[k], self.estimates[k]),
                coverage=self.estimates[k] / spec.trials,
                no_fix_fraction=self.no_fix[k] / steps if steps else float("nan"),
            )
            for k in spec.keys
        }
        return SimulationResult(spec, spec.distance_m, curves, crlb_column_m(spec),
                                self.missing)


def channel_bound_applies(spec: SimulationSpec) -> bool:
    """Whether the CRLB column is the true world's channel bound: the world's exponent or PL0
    differs from the assumed, its shadowing is correlated, or the anchors are bins."""
    true, assumed = spec.world.channel, spec.channel
    return (spec.sampling is not None or spec.world.decorrelation_m > 0
            or true.exponent != assumed.exponent or true.pl0_db != assumed.pl0_db)


def crlb_column_m(spec: SimulationSpec) -> FloatArray:
    """The CRLB column (T, N): the horizontal CRLB of every flown prefix at every target, metres.

    Where the world is the assumed model (:func:`channel_bound_applies` false), eq. (1) with
    the exponent and PL0 known and independent shadowing of sigma at every waypoint. Otherwise
    the TRUE world's bound with PL0 and the exponent unknown: its exponent and sigma, and the
    anchors' covariance from Gudmundson's correlation over their readings
    (:mod:`~companion.simulate.channel_bound`: a bin is one measurement, correlated with the
    others as its readings are). Neither has the antenna pattern, dropouts or the sensitivity.
    """
    if not channel_bound_applies(spec):
        return prefix_crlb_m(spec.waypoints_enu_m, spec.targets_enu_m, spec.channel.exponent,
                             spec.channel.shadowing_sigma_db)
    if spec.sampling is None:
        readings, starts = spec.waypoints_enu_m, np.arange(len(spec.waypoints_enu_m))
    else:
        readings, starts = spec.sampling.readings_enu_m, spec.sampling.starts
    true = spec.world.channel
    correlation = anchor_correlation(readings, starts, spec.world.decorrelation_m)
    return prefix_channel_crlb_m(spec.anchors_enu_m, spec.targets_enu_m, true.exponent,
                                 true.shadowing_sigma_db, correlation)


def simulate_experiments(
    specs: Mapping[str, SimulationSpec],
    workers: int = 1,
    on_chunk: Callable[[int, int], None] | None = None,
) -> dict[str, SimulationResult]:
    """Run every experiment, the chunks of all of them on one pool of ``workers`` processes (so
    a small experiment does not leave a core idle); ``on_chunk(done, total)`` reports progress."""
    totals = {label: _Totals(spec) for label, spec in specs.items()}
    tasks = [(label, spec, targets) for label, spec in specs.items()
             for targets in target_chunks(len(spec.targets_enu_m), spec.trials, workers)]

    def merge(i: int, part: _ChunkSums) -> None:
        label, _, targets = tasks[i]
        totals[label].add(targets, part)

    run_chunks(_simulate_chunk, [(spec, targets) for _, spec, targets in tasks], workers, merge,
               on_chunk)
    return {label: t.result() for label, t in totals.items()}


def simulation_workers(specs: Mapping[str, SimulationSpec], workers: int) -> int:
    """The worker processes ``specs`` run on: ``workers``, or one below
    ``MIN_ROWS_FOR_WORKERS`` rows."""
    rows = sum(len(s.targets_enu_m) * s.trials for s in specs.values())
    return workers if rows >= MIN_ROWS_FOR_WORKERS else 1


def simulate(
    spec: SimulationSpec,
    workers: int = 1,
    on_chunk: Callable[[int, int], None] | None = None,
) -> SimulationResult:
    """Run one experiment on ``workers`` processes; ``on_chunk(done, total)`` reports progress."""
    return simulate_experiments({"": spec}, workers, on_chunk)[""]
