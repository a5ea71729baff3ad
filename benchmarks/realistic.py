"""The realistic world (missions/realistic.yaml, issue 13) with continuous sampling: ML-CH against
the channel CRLB, beside the paper's eight strategies and ML, ML-PL0 assuming free space. Prints
figures, not a test.

    python benchmarks/realistic.py [--trials 40] [--grid 5] [--workers 2] [--smoke]

The world: true exponent 4 and PL0 8 dB where the estimators assume free space (2, 40 dB),
7 dB of shadowing correlated over 30 m, a vertical dipole, 10 % dropouts, 40 m altitude; read at
30 Hz along the lawnmower at 10 m/s and binned per 10 m of travel (361 bins; the Monte Carlo
reads 5 evenly spaced readings of each bin, docs/sampling.md). On the target grid, interior and
boundary targets apart (the estimators use the area constraint, the bound does not):

1. Final RMSE of every strategy (DRL where a reference matters) against the channel CRLB of all
   bins (the true world's exponent and sigma, PL0 and exponent unknown, the bins' correlation;
   ``monte_carlo.crlb_column_m``). Goal: ML-CH within 1.3x on interior targets.
   Beside it the same world with an isotropic receiving antenna (the bound has no antenna
   pattern, nor has ML-CH's model): ML-PL0 and ML-CH against the same bound.
2. ML-CH's predicted error: the share of trials whose true error lies inside the 95 % ellipse of
   its covariance (the sandwich grown to the profile likelihood's region), and of the sandwich
   alone, at a few flight distances and the last bin (in a batch the tracker computes no
   covariance, so ``ml_channel.fit_channel(..., covariance=True)`` is fitted again on the same
   anchors from the tracker's estimate, the bins' span and the dc as the tracker has them:
   estimated from the residuals), with its predicted RMS error beside the true one; the same
   in the isotropic world. Goal: about 95 %.
3. Waypoint readings against continuous sampling on the same flight and the same worlds (the
   waypoint readings are the shadowing field at the waypoints): ML, ML-PL0, ML-CH.
The active search against the lawnmower on this mission: benchmarks/active_search.py
--realistic (docs/search.md).
"""

from __future__ import annotations

import argparse
import math
import time
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from goals import on_boundary

from companion.config import Mission, load_mission, with_overrides
from companion.localization import History, Tracker, make_strategy
from companion.localization.circular_error import inside_ellipse
from companion.localization.ml_channel import fit_channel
from companion.localization.strategies import PAPER_STRATEGIES
from companion.simulate import SimulationSpec, draw_ranges_m, experiments, simulate
from companion.simulate.monte_carlo import crlb_column_m, run_chunks, target_chunks

FloatArray = npt.NDArray[np.float64]

MISSION = "missions/realistic.yaml"
GOAL_RATIO = 1.3
CHECKPOINTS_M = (900.0, 1800.0, 2700.0)
"""Flight distances at which ML-CH's coverage is taken, besides the last anchor."""


@dataclass(frozen=True)
class ChannelRun:
    """ML-CH per target (T,): the final RMSE of the tracker; per target and checkpoint (T, C):
    the refit's RMSE, its predicted RMS error and the share of its trials inside the 95 %
    ellipse (over the trials with a fix), and that share with the sandwich alone (the region
    not grown, ``ChannelFit.sandwich_covariance_m2``)."""

    final_rmse_m: FloatArray
    rmse_m: FloatArray
    predicted_m: FloatArray
    coverage: FloatArray
    sandwich_coverage: FloatArray


class _ChannelChunk:
    """ML-CH over a chunk of targets with its covariance at the checkpoint anchors (picklable)."""

    def __init__(self, checkpoints: tuple[int, ...]) -> None:
        self.checkpoints = checkpoints

    def __call__(self, spec: SimulationSpec, targets: list[int]) -> tuple[FloatArray, ...]:
        anchors = spec.anchors_enu_m
        ranges = np.stack([draw_ranges_m(spec, t) for t in targets])  # (t, trials, N)
        truth = spec.targets_enu_m[targets][:, None, :]
        z = np.broadcast_to(truth[..., 2], ranges.shape[:2])
        shape = (len(targets), len(self.checkpoints))
        rmse, predicted, coverage, sandwich = (np.full(shape, np.nan) for _ in range(4))
        tracker = Tracker(make_strategy("ML-CH"), "DRL", spec.solver, ranges.shape[:2], z)
        for n in range(1, len(anchors) + 1):
            step = tracker.update(History(anchors[:n], ranges[..., :n]))
            if n - 1 not in self.checkpoints:
                continue
            c = self.checkpoints.index(n - 1)
            fit = fit_channel(anchors[:n], ranges[..., :n], (step.estimate_enu_m,), z,
                              area=spec.solver.area, covariance=True,
                              decorrelation_m=spec.solver.decorrelation_m,
                              spans_m=np.full(n, spec.solver.anchor_span_m))
            error = fit.position_enu_m[..., :2] - truth[..., :2]
            cov = np.where(fit.ok[..., None, None], fit.covariance_m2, np.nan)
            ok = np.asarray(np.isfinite(cov).all(axis=(-2, -1)))
            count = np.maximum(ok.sum(axis=1), 1)
            with np.errstate(invalid="ignore"):
                coverage[:, c], sandwich[:, c] = (np.where(ok.any(axis=1), (ok & inside_ellipse(
                    error, covariance)).sum(axis=1) / count, np.nan)
                    for covariance in (cov, fit.sandwich_covariance_m2))
                rmse[:, c] = np.sqrt(np.where(ok, np.nan_to_num(error**2).sum(axis=-1), 0.0)
                                     .sum(axis=1) / count)
                predicted[:, c] = np.sqrt(np.where(ok, np.trace(np.nan_to_num(cov), axis1=-2,
                                                                axis2=-1), 0.0).sum(axis=1)
                                          / count)
        error = step.estimate_enu_m - truth
        has = np.isfinite(error).all(axis=-1)
        final = np.sqrt(np.where(has, np.nan_to_num(error**2).sum(axis=-1), 0.0).sum(axis=1)
                        / np.maximum(has.sum(axis=1), 1))
        return final, rmse, predicted, coverage, sandwich


def run_channel(spec: SimulationSpec, checkpoints: tuple[int, ...], workers: int) -> ChannelRun:
    """ML-CH on every target of ``spec`` (its own draws: ``draw_ranges_m``, as simulate's)."""
    chunks = target_chunks(len(spec.targets_enu_m))
    parts: list[tuple[FloatArray, ...]] = [() for _ in chunks]

    def merge(i: int, part: tuple[FloatArray, ...]) -> None:
        parts[i] = part

    run_chunks(_ChannelChunk(checkpoints), [(spec, c) for c in chunks], workers, merge)
    return ChannelRun(*(np.concatenate([p[k] for p in parts]) for k in range(5)))


def checkpoint_indices(spec: SimulationSpec) -> tuple[int, ...]:
    """The first anchor at or beyond each of :data:`CHECKPOINTS_M`, and the last."""
    distance = spec.distance_m
    first = [int(np.searchsorted(distance, d)) for d in CHECKPOINTS_M if d < distance[-1]]
    return (*dict.fromkeys(first), len(distance) - 1)


def _mean(values: FloatArray, rows: npt.NDArray[np.bool_]) -> float:
    chosen = values[rows]
    chosen = chosen[np.isfinite(chosen)]
    return float(chosen.mean()) if chosen.size else math.nan


def _cell(value: float, width: int = 10, digits: int = 1) -> str:
    return f"{'-':>{width}}" if not math.isfinite(value) else f"{value:{width},.{digits}f}"


def report_accuracy(final: dict[str, FloatArray], bound: FloatArray,
                    boundary: npt.NDArray[np.bool_]) -> None:
    """Final RMSE per group against the channel CRLB; the goal on ML-CH's interior ratio."""
    groups = {"interior": ~boundary, "boundary": boundary}
    crlb = {g: _mean(bound, rows) for g, rows in groups.items()}
    print(f"{'strategy':8} " + " ".join(f"{g + ' (m)':>14} {'x CRLB':>7}" for g in groups))
    for name, values in final.items():
        cells = []
        for g, rows in groups.items():
            rmse = _mean(values, rows)
            cells.append(f"{_cell(rmse, 14)} {_cell(rmse / crlb[g], 7, 2)}")
        print(f"{name:8} " + " ".join(cells))
    print(f"channel CRLB of all bins: interior {crlb['interior']:.1f} m over "
          f"{int((~boundary).sum())} targets, boundary {crlb['boundary']:.1f} m over "
          f"{int(boundary.sum())} ('-': no estimate in some trial's every bin, or none at all)")
    ratio = _mean(final["ML-CH"], ~boundary) / crlb["interior"]
    print(f"goal: ML-CH over interior targets {ratio:.2f} x channel CRLB (<= {GOAL_RATIO}): "
          f"{'PASS' if ratio <= GOAL_RATIO else 'FAIL'}")


def report_without_dipole(mission: Mission, workers: int, boundary: npt.NDArray[np.bool_]
                          ) -> tuple[ChannelRun, SimulationSpec, tuple[int, ...]]:
    """ML-PL0 and ML-CH against the channel CRLB in the world with an isotropic antenna; the
    ML-CH run (its coverage at the checkpoints), the spec and the checkpoints."""
    isotropic = with_overrides(mission, {"radio.truth.antenna": "isotropic"})
    spec = experiments(isotropic, ("ML-PL0",), ("DRL",))["grid"]
    result = simulate(spec, workers)
    checkpoints = checkpoint_indices(spec)
    channel = run_channel(spec, checkpoints, workers)
    bound = result.crlb_m[:, -1]
    groups = {"interior": ~boundary, "boundary": boundary}
    for name, values in (("ML-PL0", result.curves[("ML-PL0", "DRL")].rmse_m[:, -1]),
                         ("ML-CH", channel.final_rmse_m)):
        print(f"{name:8} " + " ".join(f"{_cell(_mean(values, rows), 14)} "
                                      f"{_cell(_mean(values, rows) / _mean(bound, rows), 7, 2)}"
                                      for rows in groups.values()))
    print(f"(the same channel CRLB as above: interior {_mean(bound, ~boundary):.1f} m, "
          f"boundary {_mean(bound, boundary):.1f} m)")
    return channel, spec, checkpoints


def report_coverage(run: ChannelRun, spec: SimulationSpec, checkpoints: tuple[int, ...],
                    boundary: npt.NDArray[np.bool_]) -> None:
    """ML-CH's 95 % coverage and predicted against true RMS error at each checkpoint."""
    print(f"{'flight (m)':>10} {'bins':>5} " + " ".join(
        f"{g + ' cover':>15} {'sandwich':>8} {'RMSE':>7} {'pred':>7}"
        for g in ("interior", "boundary")))
    for c, index in enumerate(checkpoints):
        cells = []
        for rows in (~boundary, boundary):
            cells.append(f"{_mean(run.coverage[:, c], rows):>15.1%} "
                         f"{_mean(run.sandwich_coverage[:, c], rows):>8.1%} "
                         f"{_cell(_mean(run.rmse_m[:, c], rows), 7)} "
                         f"{_cell(_mean(run.predicted_m[:, c], rows), 7)}")
        print(f"{spec.distance_m[index]:>10,.0f} {index + 1:>5} " + " ".join(cells))
    print("cover: share of trials inside the 95 % ellipse of ML-CH's covariance (goal about "
          "95 %); sandwich: the same with the sandwich alone (region not grown); RMSE and pred: "
          "true and predicted RMS error (m), target-averaged")


def compare_sampling(mission: Mission, continuous: dict[str, FloatArray],
                     continuous_bound: FloatArray, n_bins: int, workers: int,
                     boundary: npt.NDArray[np.bool_]) -> None:
    """ML, ML-PL0 and ML-CH at the waypoints against the continuous bins, the same worlds."""
    at_waypoints = with_overrides(mission, {"radio.sample_rate_hz": 0})
    spec = experiments(at_waypoints, ("ML", "ML-PL0"), ("DRL",))["grid"]
    result = simulate(spec, workers)
    channel = run_channel(spec, (len(spec.waypoints_enu_m) - 1,), workers)
    waypoint = {s: result.curves[(s, "DRL")].rmse_m[:, -1] for s in ("ML", "ML-PL0")}
    waypoint["ML-CH"] = channel.final_rmse_m
    bound = crlb_column_m(spec)[:, -1]
    bins = f"{n_bins} bins of {mission.localization.bin_m:g} m"
    print(f"{'':8} {'121 waypoints':>27} {bins:>27}")
    print(f"{'strategy':8} " + " ".join([f"{'interior':>13} {'boundary':>13}"] * 2))
    rows = [(s, waypoint[s], continuous[s]) for s in ("ML", "ML-PL0", "ML-CH")]
    rows.append(("CRLB", bound, continuous_bound))
    for name, a, b in rows:
        print(f"{name:8} " + " ".join(_cell(_mean(v, g), 13) for v in (a, b)
                                      for g in (~boundary, boundary)))
    print("final RMSE (m), target-averaged; CRLB: the channel bound of the anchors (waypoints "
          "read once; bins, their correlation)")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--trials", type=int, default=40)
    ap.add_argument("--grid", type=int, default=5)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--smoke", action="store_true",
                    help="seconds: 2 trials on a 3 x 3 grid, 30 m bins, in this process (checks "
                         "the script runs and prints its figures; they mean nothing)")
    args = ap.parse_args()
    trials, grid = (2, 3) if args.smoke else (args.trials, args.grid)
    if args.smoke:
        args.workers = 1  # starting worker processes would take most of the time
    if args.smoke:
        print("smoke run: it checks that the script runs; its figures and verdicts mean nothing")
    started = time.perf_counter()
    mission = with_overrides(load_mission(MISSION), {
        "simulation.trials": trials, "simulation.grid": grid, "simulation.targets": "grid",
        "search.mode": "lawnmower", **({"localization.bin_m": 30} if args.smoke else {})})
    spec = experiments(mission, (*PAPER_STRATEGIES, "ML", "ML-PL0"), ("DRL",))["grid"]
    assert spec.sampling is not None
    bin_m, sampling = mission.localization.bin_m, spec.sampling
    print(f"== {MISSION}: {trials} trials x {grid}^2 targets, {len(spec.anchors_enu_m)} bins of "
          f"{bin_m:g} m, {sampling.readings_per_bin or 'every one'} of the "
          f"{bin_m / sampling.step_m:.0f} readings of a bin read ==")
    result = simulate(spec, args.workers)
    checkpoints = checkpoint_indices(spec)
    channel = run_channel(spec, checkpoints, args.workers)
    boundary = on_boundary(spec, mission)
    final = {s: result.curves[(s, "DRL")].rmse_m[:, -1] for s in spec.strategies}
    final["ML-CH"] = channel.final_rmse_m
    print("\n1. final RMSE against the channel CRLB (continuous sampling)")
    report_accuracy(final, result.crlb_m[:, -1], boundary)
    print("the same world with an isotropic receiving antenna instead of the dipole:")
    isotropic = report_without_dipole(mission, args.workers, boundary)
    print("\n2. ML-CH's predicted error")
    report_coverage(channel, spec, checkpoints, boundary)
    print("the same with an isotropic receiving antenna:")
    report_coverage(*isotropic, boundary)
    print("\n3. waypoint readings against continuous sampling, the same flight and worlds")
    compare_sampling(mission, final, result.crlb_m[:, -1], len(spec.anchors_enu_m), args.workers,
                     boundary)
    print(f"\n({time.perf_counter() - started:.0f} s on {args.workers} workers)")


if __name__ == "__main__":
    main()
