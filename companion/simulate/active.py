"""Monte Carlo of the active search (``simulate --search active``) beside the fixed lawnmower.

Every trial follows the rules of :mod:`companion.search.active`, as ``fly --search active`` does:
fly the lawnmower with the primary estimator until its predicted error (the CRLB of every anchor
so far at the estimate; a held fix keeps the bound of the fix it holds) is below the trigger, the
estimate lies in the area and explains the readings (``search.active.explains_readings``), and
the anchors so far leave one line; fly the pattern planned from that waypoint, re-estimating at each
pattern waypoint; fall back to the rest of the lawnmower if the estimate leaves the pattern.

Same targets and the same lawnmower noise as the fixed-pattern simulation (``draw_ranges_m``),
so the two compare trial by trial; pattern readings are read from the same worlds (the same
shadowing field, when correlated), their independent draws keyed (seed, stream, target, 1).
Trajectories differ per trial after the trigger, so the pattern phase uses the batched ML solver
on per-trial anchors (weights mark the anchors flown), warm started from the trial's previous
estimate; hence the primary estimator must be ML or ML-PL0.
Flight distance is the length of the planned sequence up to the last waypoint measured, as in
the flight's field log.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from companion.errors import ConfigError
from companion.localization import History, Tracker, make_strategy
from companion.localization.area import AreaBox
from companion.localization.bounds import crlb_m, horizontal_covariance_m2
from companion.localization.metrics import rmse_m
from companion.localization.ml import misfit, refine_ml
from companion.localization.strategies import line_spread_m
from companion.mission import flight_distance_m
from companion.search import ActiveSearch, Pattern, left_pattern, plan_pattern, should_replan
from companion.simulate.monte_carlo import (
    SimulationSpec,
    draw_ranges_m,
    run_chunks,
    target_chunks,
    world_draw,
)

FloatArray = npt.NDArray[np.float64]

ACTIVE_ESTIMATORS = ("ML", "ML-PL0")


@dataclass(frozen=True)
class ActiveSetup:
    """The search, the primary estimator (ML or ML-PL0), the area and the flight altitude
    (ENU up, metres)."""

    search: ActiveSearch
    strategy: str
    area: AreaBox
    altitude_m: float


@dataclass(frozen=True)
class ActiveResult:
    """Per target (T,): RMSE of the final estimate over trials with one (metres), the same for
    the whole lawnmower with the same estimator and noise, the RMS CRLB of the anchors each
    trial flew at the truth, the mean flight distance (metres), and the fractions of trials
    that re-planned and that fell back. ``lawnmower_distance_m`` is the whole survey's length."""

    final_rmse_m: FloatArray
    lawnmower_rmse_m: FloatArray
    flown_crlb_m: FloatArray
    distance_m: FloatArray
    replanned: FloatArray
    fell_back: FloatArray
    lawnmower_distance_m: float


def check_strategy(strategy: str) -> None:
    """The active-search simulation needs a per-trial estimator (ML or ML-PL0)."""
    if strategy not in ACTIVE_ESTIMATORS:
        raise ConfigError("--primary (or localization.strategy)",
                          f"the active-search simulation re-estimates with ML on each trial's "
                          f"own path; set ML or ML-PL0, not {strategy}")


def check_sampling(spec: SimulationSpec) -> None:
    """The active-search simulation reads at waypoints only: refuse continuous sampling."""
    if spec.sampling is not None:
        raise ConfigError("search.mode", "the active-search simulation reads one value per "
                          "waypoint and does not sample continuously yet; pass --search "
                          "lawnmower, or --sample-rate 0 (radio.sample_rate_hz: 0)")


def simulate_active(spec: SimulationSpec, setup: ActiveSetup, workers: int = 1,
                    on_chunk: Callable[[int, int], None] | None = None) -> ActiveResult:
    """Run the active search on every target x trial of ``spec`` (waypoint readings only)."""
    check_strategy(setup.strategy)
    check_sampling(spec)
    n_targets = len(spec.targets_enu_m)
    fields = [np.zeros(n_targets) for _ in range(6)]

    chunks = target_chunks(n_targets)

    def merge(i: int, part: tuple[FloatArray, ...]) -> None:
        for out, values in zip(fields, part, strict=True):
            out[chunks[i]] = values

    run_chunks(_ActiveChunk(setup), [(spec, targets) for targets in chunks], workers, merge,
               on_chunk)
    rmse, lawn, bound, distance, replanned, fell_back = fields
    return ActiveResult(rmse, lawn, bound, distance, replanned, fell_back,
                        float(flight_distance_m(spec.waypoints_enu_m)[-1]))


class _ActiveChunk:
    """The work of one chunk of targets (a picklable callable for the worker processes)."""

    def __init__(self, setup: ActiveSetup) -> None:
        self.setup = setup

    def __call__(self, spec: SimulationSpec, targets: list[int]) -> tuple[FloatArray, ...]:
        setup, channel = self.setup, spec.channel
        wp = spec.waypoints_enu_m
        n_wp = len(wp)
        truth = spec.targets_enu_m[targets]  # (t, 3)
        ranges = np.stack([draw_ranges_m(spec, t) for t in targets])  # (t, trials, N)
        batch = ranges.shape[:2]
        z_t = np.broadcast_to(truth[:, None, 2], batch)

        # 1. the lawnmower until each trial's trigger (and to the end, for the comparison)
        tracker = Tracker(make_strategy(setup.strategy), "DRL", spec.solver, batch, z_t)
        min_spread = spec.solver.min_anchor_spread_m
        trigger = np.full(batch, -1)
        centre = np.full((*batch, 3), np.nan)
        covariance = np.full((*batch, 2, 2), np.nan)
        bound_cov = np.full((*batch, 2, 2), np.nan)
        for n in range(1, n_wp + 1):
            step = tracker.update(History(wp[:n], ranges[..., :n]))
            if (trigger >= 0).all():
                continue
            fresh = step.fix.ok
            cov = horizontal_covariance_m2(wp[:n], np.nan_to_num(step.fix.position_enu_m),
                                           channel.exponent, channel.shadowing_sigma_db)
            bound_cov = np.where(fresh[..., None, None], cov, bound_cov)
            predicted = np.sqrt(np.abs(np.trace(bound_cov, axis1=-2, axis2=-1)))
            seen = ranges[..., :n]
            residual = misfit(wp[:n], seen, step.estimate_enu_m, channel.exponent,
                              channel.shadowing_sigma_db)
            now = (trigger < 0) & should_replan(predicted, setup.search,
                                                estimate_enu_m=step.estimate_enu_m,
                                                area=setup.area, misfit=residual,
                                                readings=(~np.isnan(seen)).sum(axis=-1),
                                                off_line=n >= 2 and line_spread_m(
                                                    wp[:n, :2]) >= min_spread)
            trigger = np.where(now, n - 1, trigger)
            centre = np.where(now[..., None], step.estimate_enu_m, centre)
            covariance = np.where(now[..., None, None], bound_cov, covariance)
        lawnmower_final = step.estimate_enu_m

        # 2. the pattern, planned from the trigger waypoint
        replanned = trigger >= 0
        start = wp[np.maximum(trigger, 0)]
        pattern = plan_pattern(centre, covariance, start, setup.altitude_m, setup.area,
                               setup.search)
        points = np.nan_to_num(pattern.waypoints_enu_m)  # (t, trials, K, 3)
        k_count = points.shape[-2]
        pattern_ranges = np.stack([self._pattern_ranges(spec, t, points[i])
                                   for i, t in enumerate(targets)])
        anchors = np.concatenate([np.broadcast_to(wp, (*batch, n_wp, 3)), points], axis=-2)
        all_ranges = np.concatenate([ranges, pattern_ranges], axis=-1)
        flown = np.zeros((*batch, n_wp + k_count))
        flown[..., :n_wp] = np.arange(n_wp) <= np.where(replanned, trigger, n_wp)[..., None]
        estimate = np.where(replanned[..., None], centre, lawnmower_final)
        last = np.full(batch, -1)
        fell_back = np.zeros(batch, dtype=bool)
        unknown_pl0 = setup.strategy == "ML-PL0"
        for k in range(k_count):
            flying = replanned & ~fell_back
            if not flying.any():
                break
            flown[..., n_wp + k] = np.where(flying, 1.0, flown[..., n_wp + k])
            last = np.where(flying, k, last)
            fit = refine_ml(anchors[flying], all_ranges[flying], (estimate[flying],),
                            z_t[flying], area=spec.solver.area, unknown_pl0=unknown_pl0,
                            weights=flown[flying])
            updated = estimate[flying]
            updated = np.where(fit.ok[..., None], fit.position_enu_m, updated)
            estimate[flying] = updated
            left = np.zeros(batch, dtype=bool)
            left[flying] = left_pattern(updated, _take(pattern, flying), setup.area,
                                        setup.search)
            fell_back |= left

        # 3. the fallback: the rest of the lawnmower
        if fell_back.any():
            flown[..., :n_wp] = np.where(fell_back[..., None], 1.0, flown[..., :n_wp])
            fit = refine_ml(anchors[fell_back], all_ranges[fell_back], (estimate[fell_back],),
                            z_t[fell_back], area=spec.solver.area, unknown_pl0=unknown_pl0,
                            weights=flown[fell_back])
            estimate[fell_back] = np.where(fit.ok[..., None], fit.position_enu_m,
                                           estimate[fell_back])

        distance = _distance_m(wp, points, trigger, last, fell_back)
        final_sq = np.sum((estimate - truth[:, None, :]) ** 2, axis=-1)
        lawn_sq = np.sum((lawnmower_final - truth[:, None, :]) ** 2, axis=-1)
        # under the assumed model (crlb_column_m's channel bound of a mismatched world is
        # not computed over each trial's own anchors)
        bound = crlb_m(anchors, truth[:, None, :], channel.exponent, channel.shadowing_sigma_db,
                       weights=flown * ~np.isnan(all_ranges))
        return (_rms(final_sq), _rms(lawn_sq), _rms(np.where(np.isfinite(bound), bound**2,
                                                             np.nan)),
                distance.mean(axis=1), replanned.mean(axis=1), fell_back.mean(axis=1))

    @staticmethod
    def _pattern_ranges(spec: SimulationSpec, target: int, points: FloatArray) -> FloatArray:
        """Measured distances (trials, K) at one target's pattern waypoints (trials, K, 3):
        the worlds of its lawnmower readings, read again (reads 1)."""
        return spec.channel.distance_m(world_draw(spec, target, reads=1).rssi_dbm(points))


def _take(pattern: Pattern, rows: npt.NDArray[np.bool_]) -> Pattern:
    """The pattern of the batch elements ``rows`` (a boolean mask over the batch)."""
    return Pattern(**{f.name: getattr(pattern, f.name)[rows] for f in dataclasses.fields(pattern)})


def _rms(squared: FloatArray) -> FloatArray:
    """RMS over trials (last axis) of squared values, NaN ones left out (metrics.rmse_m)."""
    has = ~np.isnan(squared)
    return rmse_m(np.where(has, squared, 0.0).sum(axis=-1), has.sum(axis=-1))


def _distance_m(wp: FloatArray, points: FloatArray, trigger: npt.NDArray[np.int64],
                last: npt.NDArray[np.int64], fell_back: npt.NDArray[np.bool_]) -> FloatArray:
    """Length of each trial's planned sequence up to its last measured waypoint (metres)."""
    lawn = flight_distance_m(wp)
    n_wp = len(wp)
    replanned = trigger >= 0
    trig = np.maximum(trigger, 0)
    legs = np.linalg.norm(np.diff(points, axis=-2), axis=-1)
    along = np.concatenate([np.zeros((*legs.shape[:-1], 1)), np.cumsum(legs, axis=-1)], axis=-1)
    k = np.maximum(last, 0)
    to_pattern = np.linalg.norm(points[..., 0, :] - wp[trig], axis=-1)
    reached = np.take_along_axis(points, k[..., None, None], axis=-2)[..., 0, :]
    active = lawn[trig] + to_pattern + np.take_along_axis(along, k[..., None], axis=-1)[..., 0]
    resume = np.minimum(trig + 1, n_wp - 1)
    back = (np.linalg.norm(reached - wp[resume], axis=-1) + lawn[-1] - lawn[resume])
    active = np.where(fell_back & (trig + 1 < n_wp), active + back, active)
    return np.where(replanned, active, lawn[-1])
