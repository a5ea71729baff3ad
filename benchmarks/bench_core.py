"""Speed and memory of the localization core, printed as figures (not a timed test).

    python benchmarks/bench_core.py [--trials 1000] [--workers 2] [--smoke]

1. The full paper run: 11 x 11 targets x trials x 121 waypoints x the paper's eight strategies x
   SRL and DRL through `companion.simulate` (goal: under 60 s on 2 cores, peak memory under 2 GB).
   Estimates are counted for the trackers that run: a three-anchor strategy's SRL and DRL are
   one estimator (docs/localization.md), computed once and reported twice.
2. The batched solver against a straightforward per-estimate `np.linalg.lstsq` loop on the same
   anchor sets, both measured in this run (goal: >= 50x).
3. LLS-CUM's update cost at N = 100 and N = 10,000 anchors (goal: ratio <= 2).
4. simulate against a plain vectorised numpy version of the paper's DRL LLS over every anchor so
   far (CUM; eqs. (6)-(7), written here for the benchmark: at each waypoint one batched
   normal-equation solve over all targets x trials), on the same drawn ranges, in this run:
   the paper grid's eight strategies x SRL and DRL against it (goal: >= 3x), and like with like,
   simulate's CUM/DRL alone against it (its RMSE curves checked equal first). One process each.
"""

from __future__ import annotations

import argparse
import resource
import time

import numpy as np
import numpy.typing as npt

from companion.config import load_mission, with_overrides
from companion.localization import (
    REFERENCES,
    History,
    SolverOptions,
    Tracker,
    make_strategy,
)
from companion.localization.strategies import PAPER_STRATEGIES
from companion.simulate.job import experiments
from companion.simulate.monte_carlo import SimulationSpec, draw_ranges_m, simulate

FloatArray = npt.NDArray[np.float64]


def full_run(trials: int, workers: int) -> float:
    mission = with_overrides(load_mission("missions/paper.yaml"),
                             {"simulation.trials": trials, "simulation.targets": "grid"})
    spec = experiments(mission, PAPER_STRATEGIES, REFERENCES)["grid"]
    t0 = time.perf_counter()
    simulate(spec, workers)
    elapsed = time.perf_counter() - t0
    estimates = (len(spec.targets_enu_m) * trials * len(spec.waypoints_enu_m)
                 * len(spec.tracked_keys))
    peak_mb = max(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss,
                  resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss) / 1024
    print(f"full paper run: {len(spec.targets_enu_m)} targets x {trials} trials x "
          f"{len(spec.waypoints_enu_m)} waypoints x {len(spec.tracked_keys)} trackers "
          f"({len(spec.keys)} strategy-references reported)")
    print(f"  {elapsed:.1f} s wall with {workers} workers, {estimates / elapsed:,.0f} estimates/s, "
          f"peak memory of one process {peak_mb:,.0f} MB")
    return estimates / elapsed


def batched_vs_loop(trials: int, full_run_rate: float) -> None:
    """Per-estimate cost of the tracker batch against explicit A, b and np.linalg.lstsq."""
    mission = with_overrides(load_mission("missions/paper.yaml"),
                             {"simulation.trials": trials, "simulation.targets": "grid"})
    spec = experiments(mission, ("CHLM",), ("DRL",))["grid"]
    wp = spec.waypoints_enu_m
    ranges = np.stack([draw_ranges_m(spec, t) for t in range(8)])  # 8 targets x trials
    t0 = time.perf_counter()
    tracker = Tracker(make_strategy("CHLM"), "DRL", SolverOptions(), ranges.shape[:2], 0.0)
    selections = []
    for n in range(1, len(wp) + 1):
        step = tracker.update(History(wp[:n], ranges[..., :n]))
        selections.append(step.selection)
    batched = (time.perf_counter() - t0) / (ranges.shape[0] * ranges.shape[1] * len(wp))
    # the straightforward way: one estimate at a time, A and b of eqs. (6)-(7), lstsq
    flat = ranges.reshape(-1, len(wp))
    sample = [(i, n) for i in range(0, len(flat), max(1, len(flat) // 40)) for n in range(3, 121)]
    t0 = time.perf_counter()
    for i, n in sample:
        sel = selections[n - 1]
        idx = np.arange(n) if sel is None or sel.indices is None else sel.indices
        d = flat[i, idx]
        p = wp[idx, :2]
        h2 = d**2 - wp[idx, 2] ** 2
        r = int(np.argmin(d))
        rows = np.arange(len(idx)) != r
        a = 2 * (p[rows] - p[r])
        b = h2[r] - h2[rows] + (p[rows] ** 2).sum(1) - (p[r] ** 2).sum()
        np.linalg.lstsq(a, b, rcond=None)
    loop = (time.perf_counter() - t0) / len(sample)
    print(f"per-estimate lstsq loop: {1e6 * loop:.1f} us/estimate; batched CHLM/DRL alone, one "
          f"process: {1e6 * batched:.2f} us/estimate ({loop / batched:.0f}x); the full paper run: "
          f"{1e6 / full_run_rate:.3f} us/estimate ({loop * full_run_rate:.0f}x, goal >= 50x)")


def cum_update_cost(large: int = 10_000) -> None:
    """Seconds per LLS-CUM update around N = 100 and N = ``large`` (a live flight, batch ())."""
    rng = np.random.default_rng(0)
    n_total = large + 100
    track = np.cumsum(rng.normal(0, 5, (n_total, 3)), axis=0) + np.array([0.0, 0.0, 30.0])
    ranges = np.linalg.norm(track - [50, 80, 0], axis=1) * rng.uniform(0.9, 1.1, n_total)
    tracker = Tracker(make_strategy("CUM"), "DRL", SolverOptions(), (), 0.0)
    cost: dict[int, float] = {}
    for n in range(1, n_total + 1):
        t0 = time.perf_counter()
        tracker.update(History(track[:n], ranges[:n]))
        dt = time.perf_counter() - t0
        for mark in (100, large):
            if mark <= n < mark + 100:
                cost[mark] = cost.get(mark, 0.0) + dt / 100
    print(f"CUM update: {1e6 * cost[100]:.0f} us at N = 100, {1e6 * cost[large]:.0f} us at "
          f"N = {large:,}, ratio {cost[large] / cost[100]:.2f} (goal <= 2 at N = 10,000)")


def numpy_drl_cum_rmse_m(spec: SimulationSpec) -> FloatArray:
    """The reference: RMSE (targets, N) over the trials of LLS-CUM with the dynamic reference
    (the smallest measured range, first of ties), metres; NaN before three anchors span the
    plane. Eqs. (6)-(7): 2 (p_i - p_r) . x = h_r - h_i + |p_i|^2 - |p_r|^2 with
    h_i = max(d_i^2 - (z_i - z_t)^2, 0), solved as the normal equations of all trials x
    targets at once (the reference's own row is zero and drops out)."""
    ranges = np.stack([draw_ranges_m(spec, t) for t in range(len(spec.targets_enu_m))])
    truth = spec.targets_enu_m[:, None, :2]
    wp = spec.waypoints_enu_m
    h_all = np.maximum(ranges**2 - (wp[:, 2] - spec.targets_enu_m[:, None, None, 2]) ** 2, 0.0)
    rows = ranges.shape[0] * ranges.shape[1]
    flat_h, flat_d = h_all.reshape(rows, -1), ranges.reshape(rows, -1)
    rmse = np.full((ranges.shape[0], len(wp)), np.nan)
    for n in range(3, len(wp) + 1):
        p, h = wp[:n, :2], flat_h[:, :n]
        r = np.argmin(flat_d[:, :n], axis=1)
        a = 2.0 * (p[None] - p[r][:, None])                                  # (rows, n, 2)
        b = (h[np.arange(rows), r][:, None] - h + (p**2).sum(1)[None]
             - (p[r] ** 2).sum(1)[:, None])                                  # (rows, n)
        ata = np.einsum("tni,tnj->tij", a, a)
        atb = np.einsum("tni,tn->ti", a, b)
        det = ata[:, 0, 0] * ata[:, 1, 1] - ata[:, 0, 1] ** 2
        singular = det <= 1e-9 * (ata[:, 0, 0] + ata[:, 1, 1]) ** 2
        ata[singular] = np.eye(2)
        x = np.linalg.solve(ata, atb[..., None])[..., 0]
        x[singular] = np.nan
        err_sq = ((x.reshape(ranges.shape[:2] + (2,)) - truth) ** 2).sum(-1)
        rmse[:, n - 1] = np.sqrt(np.nanmean(err_sq, axis=1)) if not singular.all() else np.nan
    return rmse


def vs_numpy_reference(trials: int) -> None:
    """simulate (one process) against :func:`numpy_drl_cum_rmse_m` on the paper grid."""
    mission = with_overrides(load_mission("missions/paper.yaml"),
                             {"simulation.trials": trials, "simulation.targets": "grid"})
    grid = experiments(mission, PAPER_STRATEGIES, REFERENCES)["grid"]
    cum = experiments(mission, ("CUM",), ("DRL",))["grid"]
    t0 = time.perf_counter()
    reference = numpy_drl_cum_rmse_m(cum)
    t_reference = time.perf_counter() - t0
    t0 = time.perf_counter()
    ours = simulate(cum, 1).curves[("CUM", "DRL")].rmse_m
    t_cum = time.perf_counter() - t0
    spanned = ~np.isnan(reference)
    np.testing.assert_allclose(ours[spanned], reference[spanned], rtol=1e-6, atol=1e-9)
    t0 = time.perf_counter()
    simulate(grid, 1)
    t_grid = time.perf_counter() - t0
    print(f"paper grid, {trials} trials x {len(grid.targets_enu_m)} targets x "
          f"{len(grid.waypoints_enu_m)} waypoints, one process each: the numpy DRL LLS "
          f"reference (CUM) {t_reference:.1f} s; simulate CUM/DRL alone {t_cum:.1f} s "
          f"({t_reference / t_cum:.1f}x, same RMSE curves); simulate's {len(grid.keys)} "
          f"strategy-references {t_grid:.1f} s ({t_reference / t_grid:.2f}x, goal >= 3x)")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--trials", type=int, default=1000)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--smoke", action="store_true",
                    help="seconds, not minutes: 4 trials, CUM to N = 1,000 (checks the script "
                         "runs and prints its figures; the figures mean nothing)")
    args = ap.parse_args()
    trials = 4 if args.smoke else args.trials
    if args.smoke:
        print("smoke run: it checks that the script runs; its figures and verdicts mean nothing")
    cum_update_cost(1_000 if args.smoke else 10_000)
    rate = full_run(trials, args.workers)
    batched_vs_loop(min(trials, 200), rate)
    vs_numpy_reference(4 if args.smoke else 200)


if __name__ == "__main__":
    main()
