"""Monte Carlo of the active search (``simulate --search active``) beside the fixed lawnmower.

Every trial follows the rules of :mod:`companion.search.active`, as ``fly --search active`` does:
fly the lawnmower with the primary estimator until its stated 95 % radius is below the
trigger and the rules' other tests pass (:mod:`~companion.simulate.active.primary` reads them
from the primary as the flight's localizer does, with the same functions: ML-CH's own
covariance and outside flag, or the posterior and misfit of ML and ML-PL0); plan the pattern
around the estimate, with the matrix behind that radius, from the last waypoint reached, inside
the survey, or bounded by the geofence alone where ML-CH found the emitter outside; fly it,
re-estimating at each anchor; fall back to the rest of the lawnmower if the estimate leaves
the pattern. Home (the geofence's centre) is the mission origin, as for ``fly --sitl-stub``.

Anchors are the mission's: one reading per waypoint, or with continuous sampling
(``SimulationSpec.sampling``) bins of ``localization.bin_m`` metres of travel of readings
every speed / rate metres along every leg flown (:func:`~companion.simulate.sampling.
leg_bins`): the vehicle turns towards the pattern at the last reading of the bin that
triggered, and towards the rest of the lawnmower at the last reading of the bin that left the
pattern (a flight turns a little later, once the new plan is up). The travel and the bins run
on across the turns as in a flight's one binner.

Same targets and the same lawnmower readings as the fixed-pattern simulation
(``draw_ranges_m``), so the two compare trial by trial; later readings come from the same
worlds (the same shadowing field, when correlated), their independent draws keyed (seed,
stream, target, 1) on the pattern and (..., 2) on the fallback (waypoint readings of the
fallback are the lawnmower's). Trajectories differ per trial after the trigger, so the
primary (ML, ML-PL0 or ML-CH) is refitted on per-trial anchors (weights mark the anchors
flown). Flight distance is, with waypoint readings, the length of the planned sequence up to
the last waypoint measured (as the flight's field log); with continuous sampling the travel
at the last bin flown. ``ActiveSetup.budget_m`` ends every trial's flight there.

The package: this module runs the trials; :mod:`.legs` reads the legs flown after the trigger,
:mod:`.primary` reads the primary as the flight's localizer does, :mod:`.output` writes the
table and CSV.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from companion.errors import ConfigError
from companion.localization import History, Tracker, make_strategy
from companion.localization.area import AreaBox
from companion.localization.binning import bin_by_travel
from companion.localization.bounds import crlb_m
from companion.localization.metrics import rmse_m
from companion.localization.strategies import line_spread_m
from companion.mission import flight_distance_m
from companion.search import ActiveSearch, Pattern, left_pattern, plan_pattern, should_replan
from companion.simulate.active.legs import (
    Flight,
    below_since,
    fly,
    pad,
    pad_ranges,
    read_ranges,
    waypoint_legs,
)
from companion.simulate.active.primary import SurveyWatch, TrialRefit
from companion.simulate.monte_carlo import (
    SimulationSpec,
    draw_ranges_m,
    run_chunks,
    target_chunks,
)
from companion.simulate.sampling import EXACT, leg_bins, leg_readings_enu_m, path_readings_enu_m

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]
IntArray = npt.NDArray[np.int64]

ACTIVE_ESTIMATORS = ("ML", "ML-PL0", "ML-CH")


@dataclass(frozen=True, kw_only=True)
class ActiveSetup:
    """The search, the primary estimator (:data:`ACTIVE_ESTIMATORS`), the area, the flight
    altitude (ENU up, metres), the geofence (``geofence_m`` horizontal metres about
    ``home_enu_m``), the threshold theta (metres) and an optional flight-distance budget
    (metres; None: none)."""

    search: ActiveSearch
    strategy: str
    area: AreaBox
    altitude_m: float
    geofence_m: float | None = None
    home_enu_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    threshold_m: float = 20.0
    budget_m: float | None = None


@dataclass(frozen=True)
class ActiveTrials:
    """Per trial (t, trials) of a chunk of targets: the final estimates (..., 3) of the search
    and of the whole lawnmower, and the lawnmower's at the flight distance the search flew;
    the re-plan's anchor index (-1: none), whether it went outside the survey, its pattern
    (..., K, 3; NaN without one), whether the trial fell back; the flight distance, the
    distance from which the error stayed below theta (NaN: it ended above) for the search and
    the lawnmower (metres), and the CRLB (metres) of the anchors the search flew, at the
    truth, under the assumed model."""

    final_enu_m: FloatArray
    lawnmower_enu_m: FloatArray
    lawnmower_at_distance_enu_m: FloatArray
    trigger: IntArray
    outside: BoolArray
    pattern_enu_m: FloatArray
    fell_back: BoolArray
    distance_m: FloatArray
    theta_distance_m: FloatArray
    lawnmower_theta_distance_m: FloatArray
    flown_crlb_m: FloatArray


@dataclass(frozen=True)
class ActiveResult:
    """Per target (T,): RMSE of the final estimate over trials with one (metres), the same for
    the whole lawnmower with the same estimator and noise and for the lawnmower cut at each
    trial's flight distance, the RMS CRLB of the anchors each trial flew at the truth, the
    mean flight distance (metres), the fractions of trials that re-planned, re-planned
    outside the survey and fell back; the mean distance to theta over the trials that ended
    below it and that fraction, and the median final error (metres), for the search and the
    lawnmower. ``lawnmower_distance_m`` is the whole survey's flight distance."""

    final_rmse_m: FloatArray
    lawnmower_rmse_m: FloatArray
    flown_crlb_m: FloatArray
    distance_m: FloatArray
    replanned: FloatArray
    fell_back: FloatArray
    lawnmower_distance_m: float
    lawnmower_at_distance_rmse_m: FloatArray
    outside: FloatArray
    theta_distance_m: FloatArray
    theta_reached: FloatArray
    lawnmower_theta_distance_m: FloatArray
    lawnmower_theta_reached: FloatArray
    final_median_m: FloatArray
    lawnmower_median_m: FloatArray


def check_strategy(strategy: str) -> None:
    """The active-search simulation needs a per-trial estimator (ML, ML-PL0 or ML-CH)."""
    if strategy not in ACTIVE_ESTIMATORS:
        raise ConfigError("--primary (or localization.strategy)",
                          f"the active-search simulation re-estimates on each trial's own "
                          f"path; set ML, ML-PL0 or ML-CH, not {strategy}")


def simulate_active(spec: SimulationSpec, setup: ActiveSetup, workers: int = 1,
                    on_chunk: Callable[[int, int], None] | None = None) -> ActiveResult:
    """Run the active search on every target x trial of ``spec``."""
    check_strategy(setup.strategy)
    n_targets = len(spec.targets_enu_m)
    fields = [np.zeros(n_targets) for _ in range(14)]
    chunks = target_chunks(n_targets)

    def merge(i: int, part: tuple[FloatArray, ...]) -> None:
        for out, values in zip(fields, part, strict=True):
            out[chunks[i]] = values

    run_chunks(_ActiveChunk(setup), [(spec, targets) for targets in chunks], workers, merge,
               on_chunk)
    (rmse, lawn, bound, distance, replanned, fell_back, at_distance, outside, theta, reached,
     lawn_theta, lawn_reached, median, lawn_median) = fields
    return ActiveResult(rmse, lawn, bound, distance, replanned, fell_back,
                        float(spec.distance_m[-1]), at_distance, outside, theta, reached,
                        lawn_theta, lawn_reached, median, lawn_median)


class _ActiveChunk:
    """The work of one chunk of targets (a picklable callable for the worker processes)."""

    def __init__(self, setup: ActiveSetup) -> None:
        self.setup = setup

    def __call__(self, spec: SimulationSpec, targets: list[int]) -> tuple[FloatArray, ...]:
        r = run_trials(spec, self.setup, targets)
        truth = spec.targets_enu_m[targets][:, None, :]

        def sq(estimate: FloatArray) -> FloatArray:
            return np.sum((estimate - truth) ** 2, axis=-1)

        def theta(distance: FloatArray) -> tuple[FloatArray, FloatArray]:
            reached = np.isfinite(distance)
            with np.errstate(invalid="ignore"):
                mean = np.nansum(distance, axis=1) / reached.sum(axis=1)
            return mean, reached.mean(axis=1)

        return (_rms(sq(r.final_enu_m)), _rms(sq(r.lawnmower_enu_m)),
                _rms(np.where(np.isfinite(r.flown_crlb_m), r.flown_crlb_m**2, np.nan)),
                r.distance_m.mean(axis=1), (r.trigger >= 0).mean(axis=1),
                r.fell_back.mean(axis=1), _rms(sq(r.lawnmower_at_distance_enu_m)),
                r.outside.mean(axis=1), *theta(r.theta_distance_m),
                *theta(r.lawnmower_theta_distance_m),
                np.nanmedian(np.sqrt(sq(r.final_enu_m)), axis=1),
                np.nanmedian(np.sqrt(sq(r.lawnmower_enu_m)), axis=1))


def run_trials(spec: SimulationSpec, setup: ActiveSetup, targets: list[int]) -> ActiveTrials:
    """The active search on ``targets`` (indices into ``spec.targets_enu_m``) x trials."""
    check_strategy(setup.strategy)
    wp, anchors, dist = spec.waypoints_enu_m, spec.anchors_enu_m, spec.distance_m
    m, search, channel = len(anchors), setup.search, spec.channel
    truth = spec.targets_enu_m[targets]  # (t, 3)
    ranges = np.stack([draw_ranges_m(spec, t) for t in targets])  # (t, trials, M)
    batch = ranges.shape[:2]
    rows = int(np.prod(batch))
    z_t = np.broadcast_to(truth[:, None, 2], batch)

    # 1. the lawnmower until each trial's trigger (and to the end, for the comparison)
    tracker = Tracker(make_strategy(setup.strategy), "DRL", spec.solver, batch, z_t)
    watch = SurveyWatch(tracker, setup.area, channel.exponent, channel.shadowing_sigma_db)
    trigger = np.full(batch, -1)
    centre = np.full((*batch, 3), np.nan)
    covariance = np.full((*batch, 2, 2), np.nan)
    outside, released = np.zeros(batch, dtype=bool), np.zeros(batch, dtype=bool)
    scale = np.full(batch, np.nan)
    lawn = np.full((*batch, m, 3), np.nan)
    lawn_below, below = np.full(batch, np.nan), np.full(batch, np.nan)
    for n in range(1, m + 1):
        step = tracker.update(History(anchors[:n], ranges[..., :n]))
        lawn[..., n - 1, :] = step.estimate_enu_m
        lawn_below = below_since(lawn_below, step.estimate_enu_m, truth[:, None],
                                 setup.threshold_m, dist[n - 1])
        pending = trigger < 0
        if not pending.any():
            continue
        radius, found_outside, residual = watch.after(anchors[:n], ranges[..., :n], step,
                                                      pending)
        seen = ranges[..., :n]
        now = pending & should_replan(
            radius, search, estimate_enu_m=step.estimate_enu_m, area=setup.area,
            misfit=residual, readings=(~np.isnan(seen)).sum(axis=-1),
            off_line=n >= 2 and line_spread_m(anchors[:n, :2]) >= spec.solver.min_anchor_spread_m,
            outside=found_outside)
        trigger = np.where(now, n - 1, trigger)
        centre = np.where(now[..., None], step.estimate_enu_m, centre)
        covariance = np.where(now[..., None, None], watch.covariance_m2, covariance)
        outside = np.where(now, found_outside, outside)
        released = np.where(now, watch.released, released)
        scale = np.where(now, watch.scale_ln, scale)
        below = np.where(now, lawn_below, below)
    lawnmower_final = step.estimate_enu_m

    # 2. the pattern, planned from the last waypoint reached at the trigger
    trig, out_flat = trigger.reshape(-1), outside.reshape(-1)
    replanned = trig >= 0
    at = np.maximum(trig, 0)
    sampling = spec.sampling
    if sampling is None:
        reached, every, last_read = at, wp, at
    else:
        every = path_readings_enu_m(wp, sampling.step_m)
        member = bin_by_travel(every, np.ones(len(every)), sampling.bin_m, EXACT).member
        last_read = (np.searchsorted(member, np.arange(m), side="right") - 1)[at]
        arc = flight_distance_m(wp)
        reached = np.searchsorted(arc, last_read * sampling.step_m + 1e-9, side="right") - 1
    pattern = _plan(centre.reshape(-1, 3), covariance.reshape(-1, 2, 2), wp[reached], out_flat,
                    setup)
    points = pattern.waypoints_enu_m  # (B, K, 3), NaN without a re-plan
    flight = Flight(np.broadcast_to(anchors, (rows, m, 3)).copy(), ranges.reshape(rows, m),
                     (np.arange(m) <= np.where(replanned, trig, m)[:, None]).astype(float),
                     np.where(replanned[:, None], centre.reshape(-1, 3),
                              lawnmower_final.reshape(-1, 3)),
                     np.where(replanned, dist[at], dist[-1]), below.reshape(-1))
    refit = TrialRefit(setup.strategy, spec.solver, z_t.reshape(-1), released.reshape(-1),
                       scale.reshape(-1))
    truth_flat = np.repeat(truth, batch[1], axis=0)
    if sampling is None:
        legs = waypoint_legs([p if ok else p[:0] for p, ok in zip(points, replanned,
                                                                     strict=True)],
                             read_ranges(spec, targets, points, 1), wp[at], flight.distance)
        readings: list[FloatArray] = []
    else:
        prefixes = [every[:k + 1] for k in last_read]
        readings = [leg_readings_enu_m(pre, p, sampling.step_m) if ok else pre[:0]
                    for pre, p, ok in zip(prefixes, points, replanned, strict=True)]
        legs = leg_bins(prefixes, readings, read_ranges(spec, targets, pad(readings), 1),
                        sampling.bin_m)

    def left(flying: BoolArray, estimate: FloatArray) -> BoolArray:
        mine = _take(pattern, flying)
        return np.where(out_flat[flying], left_pattern(estimate, mine, None, search),
                        left_pattern(estimate, mine, setup.area, search))

    exit_at, fell_back = fly(flight, legs, flight.extend(legs), replanned.copy(), refit,
                              truth_flat, setup.threshold_m, setup.budget_m, left)

    # 3. the fallback: the rest of the lawnmower from the waypoint after the one reached
    resume = reached + 1
    fell_back &= resume < len(wp)
    if fell_back.any():
        exit_at = np.maximum(exit_at, 0)
        turn = legs.turn_enu_m[np.arange(rows), exit_at]
        rest = [wp[r:] if f else wp[:0] for r, f in zip(resume, fell_back, strict=True)]
        if sampling is None:
            lawn_ranges = ranges.reshape(rows, m)
            back = waypoint_legs(rest, pad_ranges([lawn_ranges[b, r:] if f else
                                                     lawn_ranges[b, :0] for b, (r, f) in
                                                     enumerate(zip(resume, fell_back,
                                                                   strict=True))]),
                                  turn, flight.distance)
        else:
            prefixes = [np.vstack([every[:k + 1], seen[:legs.turn_index[b, exit_at[b]] + 1]])
                        if f else every[:1] for b, (k, seen, f) in
                        enumerate(zip(last_read, readings, fell_back, strict=True))]
            more = [leg_readings_enu_m(pre, r, sampling.step_m) if f else pre[:0]
                    for pre, r, f in zip(prefixes, rest, fell_back, strict=True)]
            back = leg_bins(prefixes, more, read_ranges(spec, targets, pad(more), 2),
                            sampling.bin_m)
        fly(flight, back, flight.extend(back), fell_back.copy(), refit, truth_flat,
            setup.threshold_m, setup.budget_m, None)

    index = np.clip(np.searchsorted(dist, flight.distance, side="right") - 1, 0, m - 1)
    at_distance = lawn.reshape(rows, m, 3)[np.arange(rows), index]
    bound = crlb_m(flight.anchors, truth_flat, channel.exponent, channel.shadowing_sigma_db,
                   weights=flight.weights * ~np.isnan(flight.ranges))

    def shaped(values: npt.NDArray[Any]) -> npt.NDArray[Any]:
        return values.reshape(*batch, *values.shape[1:])

    return ActiveTrials(
        shaped(flight.estimate), lawnmower_final, shaped(at_distance), trigger,
        outside & (trigger >= 0), shaped(points), shaped(fell_back), shaped(flight.distance),
        shaped(np.where(replanned, flight.below, lawn_below.reshape(-1))), lawn_below,
        shaped(bound))


def _plan(centre: FloatArray, covariance: FloatArray, start: FloatArray, outside: BoolArray,
          setup: ActiveSetup) -> Pattern:
    """The patterns (B) as the flight plans them: inside the survey and the geofence, or
    where the estimate was found outside, within the geofence alone."""
    home = np.asarray(setup.home_enu_m, dtype=float)

    def plan(area: AreaBox | None) -> Pattern:
        return plan_pattern(centre, covariance, start, setup.altitude_m, area, setup.search,
                            home if setup.geofence_m is not None else None, setup.geofence_m)

    inside, beyond = plan(setup.area), plan(None)
    return Pattern(**{f.name: np.where(
        outside.reshape(outside.shape + (1,) * (getattr(inside, f.name).ndim - 1)),
        getattr(beyond, f.name), getattr(inside, f.name)) for f in dataclasses.fields(Pattern)})


def _take(pattern: Pattern, rows: BoolArray) -> Pattern:
    """The pattern of the batch elements ``rows`` (a boolean mask over the batch)."""
    return Pattern(**{f.name: getattr(pattern, f.name)[rows] for f in dataclasses.fields(pattern)})


def _rms(squared: FloatArray) -> FloatArray:
    """RMS over trials (last axis) of squared values, NaN ones left out (metrics.rmse_m)."""
    has = ~np.isnan(squared)
    return rmse_m(np.where(has, squared, 0.0).sum(axis=-1), has.sum(axis=-1))
