"""Flying each trial's own legs after the active search's re-plan, in the Monte Carlo
(:mod:`~companion.simulate.active`): the anchors so far of every trial, the legs' anchors
appended, flown anchor by anchor with the primary refitted at each (a row mask: the trials
still on a leg). Positions ENU metres, distances metres."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from companion.simulate.active.primary import TrialRefit
from companion.simulate.monte_carlo import SimulationSpec, world_draw
from companion.simulate.sampling import LegBins

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]
IntArray = npt.NDArray[np.int64]


@dataclass
class Flight:
    """Every trial's anchors so far (B, S, 3), their ranges (B, S) and 0/1 weights (the anchors
    flown), estimate (B, 3), flight distance (B,) and the distance since which its error has
    stayed below theta (B,; NaN: above now)."""

    anchors: FloatArray
    ranges: FloatArray
    weights: FloatArray
    estimate: FloatArray
    distance: FloatArray
    below: FloatArray

    def extend(self, legs: LegBins) -> int:
        """Append the legs' bins (unflown) as anchors; return the column of the first."""
        base = self.anchors.shape[1]
        filler = self.anchors[:, :1]  # padding sits at a real anchor, weight 0
        self.anchors = np.concatenate(
            [self.anchors, np.where(np.isnan(legs.bins_enu_m), filler, legs.bins_enu_m)], axis=1)
        self.ranges = np.concatenate([self.ranges, legs.ranges_m], axis=1)
        self.weights = np.concatenate([self.weights, np.zeros(legs.ranges_m.shape)], axis=1)
        return base


def fly(flight: Flight, legs: LegBins, base: int, active: BoolArray, refit: TrialRefit,
         truth: FloatArray, theta_m: float, budget_m: float | None,
        stop: Callable[[BoolArray, FloatArray], BoolArray] | None
         ) -> tuple[IntArray, BoolArray]:
    """Fly the ``active`` rows' legs bin by bin (anchor columns from ``base``), refitting at
    each; within the budget; ``stop`` ends a row's leg (it left the pattern). Returns each
    row's last bin flown (-1: none) and whether ``stop`` ended it."""
    last = np.full(len(active), -1)
    stopped = np.zeros(len(active), dtype=bool)
    for k in range(int(legs.count.max(initial=0))):
        flying = active & (k < legs.count)
        if budget_m is not None:
            over = flying & ~(legs.close_m[:, k] <= budget_m)
            active &= ~over
            flying &= ~over
        if not flying.any():
            break
        flight.weights[flying, base + k] = 1.0
        estimate = refit(flying, flight.anchors[flying], flight.ranges[flying],
                         flight.weights[flying], flight.estimate[flying])
        flight.estimate[flying] = estimate
        flight.distance[flying] = legs.close_m[flying, k]
        flight.below[flying] = below_since(flight.below[flying], estimate, truth[flying],
                                            theta_m, legs.close_m[flying, k])
        last[flying] = k
        if stop is not None:
            gone = np.zeros(len(active), dtype=bool)
            gone[flying] = stop(flying, estimate)
            stopped |= gone
            active &= ~gone
    return last, stopped


def below_since(since: FloatArray, estimate_enu_m: FloatArray, truth_enu_m: FloatArray,
                 theta_m: float, distance_m: npt.ArrayLike) -> FloatArray:
    """The flight distance since which the error has stayed below theta (NaN: above now)."""
    with np.errstate(invalid="ignore"):
        below = np.linalg.norm(estimate_enu_m - truth_enu_m, axis=-1) < theta_m
    return np.where(below, np.where(np.isnan(since), distance_m, since), np.nan)


def waypoint_legs(points: list[FloatArray], ranges_m: FloatArray, from_enu_m: FloatArray,
                   from_distance_m: FloatArray) -> LegBins:
    """Waypoint readings as legs: one anchor per waypoint of each row's ``points`` (P_b, 3)
    with ``ranges_m`` (B, >= P), its distance the planned sequence's from ``from_enu_m``
    (B, 3) at ``from_distance_m`` (B,)."""
    padded = pad(points)
    width = padded.shape[1]
    path = np.concatenate([from_enu_m[:, None], padded], axis=1)
    close = from_distance_m[:, None] + np.cumsum(
        np.linalg.norm(np.diff(path, axis=1), axis=-1), axis=1)
    return LegBins(bins_enu_m=padded, ranges_m=ranges_m[:, :width], close_m=close,
                   turn_enu_m=padded,
                   turn_index=np.broadcast_to(np.arange(width), padded.shape[:2]).copy(),
                   count=np.array([len(p) for p in points], dtype=np.int64))


def pad(rows: list[FloatArray]) -> FloatArray:
    """Positions (P_b, 3) per row as one array (B, max P, 3), NaN-padded."""
    out = np.full((len(rows), max((len(r) for r in rows), default=0), 3), np.nan)
    for b, r in enumerate(rows):
        out[b, :len(r)] = r
    return out


def pad_ranges(rows: list[FloatArray]) -> FloatArray:
    """Ranges (P_b,) per row as one array (B, max P), NaN-padded."""
    out = np.full((len(rows), max((len(r) for r in rows), default=0)), np.nan)
    for b, r in enumerate(rows):
        out[b, :len(r)] = r
    return out


def read_ranges(spec: SimulationSpec, targets: list[int], positions_enu_m: FloatArray,
          reads: int) -> FloatArray:
    """Measured distances (B, P) at each row's positions (B, P, 3) (NaN: none), B = targets x
    trials: the worlds of the lawnmower's readings read again (set ``reads``)."""
    per = spec.trials
    return np.concatenate([spec.channel.distance_m(world_draw(spec, t, reads=reads).rssi_dbm(
        positions_enu_m[i * per:(i + 1) * per])) for i, t in enumerate(targets)])
