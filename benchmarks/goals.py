"""Issue 7's goals beside the paper's Table I, at the paper's parameters (missions/paper.yaml) and
at field-like ones (missions/field.yaml: sigma 4 dB, h 30 m). Prints figures, not a test.

    python benchmarks/goals.py [--trials 200] [--grid 11] [--workers 2] [--smoke]

Per mission, on the target grid (DRL where a reference matters), every comparison in this run:
1. Accuracy: long-term RMSE of CUM (the paper's best) and the estimators (WLLS, ML, ML-PL0,
   HYBRID) against the CRLB of the full anchor set, over interior and boundary targets apart.
   The estimators know that the target is inside the survey (``area_constraint``); the CRLB
   does not, so on the boundary, where the constraint removes about half of the error, an
   estimator can beat it. Interior targets are the efficiency figure, and the goal uses them:
   the best estimator within 1.1x the CRLB.
2. Required flight distance (all targets): the fastest estimator against our own CUM at the same
   noise and against the flight-distance limit (the CRLB's). Goals: within 1.2x the limit, and
   shorter than CUM's. The paper's CUM (960 m) is printed for reference only: the paper does not
   give its noise.
3. The active search with the mission's search section and primary ML, on this grid and seed and
   on a grid and seed its defaults were not tuned on. Goals: final error over interior targets
   within 1.2x the CRLB of the anchors flown (boundary targets apart, as in 1.); the lawnmower's
   final accuracy (same estimator and noise) in at most half the lawnmower's flight distance.
4. Speed of ML with all 121 anchors in two cases: in batch (the Monte Carlo's, start outside the
   timer) and live (a batch of one: the whole tracker update a flight pays at its 121st
   waypoint, start included), each against CUM and scipy.optimize.least_squares in the same
   case. Goal: live ML under 1 ms per estimate.
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np
from reproduce_table1 import PAPER_DISTANCE_M
from scipy.optimize import least_squares

from companion.config import Mission, load_mission, with_overrides
from companion.localization import History, SolverOptions, Tracker, make_strategy
from companion.localization.area import AreaBox
from companion.localization.ml import refine_ml
from companion.localization.wlls import WeightedSums
from companion.mission import area_corners_enu_m
from companion.simulate import SimulationResult, SimulationSpec, draw_ranges_m, experiments
from companion.simulate.active import simulate_active
from companion.simulate.job import active_setup
from companion.simulate.monte_carlo import simulate
from companion.simulate.output import SummaryRow, summarize

MISSIONS = ("missions/paper.yaml", "missions/field.yaml")
STRATEGIES = ("CUM", "WLLS", "ML", "ML-PL0", "HYBRID")
ESTIMATORS = ("WLLS", "ML", "ML-PL0", "HYBRID")
HELD_OUT_GRID = 10
"""Targets every 33.3 m: off the 30 m flight lines and the tuning grids (6 x 6, 11 x 11)."""
HELD_OUT_SEED_OFFSET = 1000


def _verdict(ok: bool) -> str:
    return "met" if ok else "MISSED"


def on_boundary(spec: SimulationSpec, mission: Mission) -> np.ndarray:
    """True (T,) for targets on the edge of the survey area."""
    area = AreaBox.from_corners(area_corners_enu_m(mission.survey.area()))
    uv = area.to_local(spec.targets_enu_m)
    tol = 1e-6
    return ((uv[:, 0] < tol) | (uv[:, 0] > area.width_m - tol)
            | (uv[:, 1] < tol) | (uv[:, 1] > area.height_m - tol))


def report_accuracy(result: SimulationResult, boundary: np.ndarray) -> None:
    """Long-term RMSE over interior and boundary targets, each against its targets' CRLB."""
    groups = {"interior": ~boundary, "boundary": boundary}
    crlb = {g: float(result.crlb_m[rows, -1].mean()) for g, rows in groups.items()}
    print(f"{'strategy':8} " + " ".join(f"{g + ' (m)':>14} {'x CRLB':>7}" for g in groups))
    for (strategy, _), curves in result.curves.items():
        cells = []
        for g, rows in groups.items():
            rmse = float(curves.rmse_m[rows, -1].mean())
            cells.append(f"{rmse:14.3f} {rmse / crlb[g]:7.2f}")
        print(f"{strategy:8} " + " ".join(cells))
    print(f"CRLB of all anchors: interior {crlb['interior']:.3f} m over "
          f"{int((~boundary).sum())} targets, boundary {crlb['boundary']:.3f} m over "
          f"{int(boundary.sum())} (a bound without the area constraint the estimators use)")
    best = min(ESTIMATORS, key=lambda s: float(result.curves[(s, "DRL")].rmse_m[~boundary, -1]
                                               .mean()))
    ratio = float(result.curves[(best, "DRL")].rmse_m[~boundary, -1].mean()) / crlb["interior"]
    print(f"goal: best estimator ({best}) over interior targets {ratio:.2f} x CRLB (<= 1.1): "
          f"{_verdict(ratio <= 1.1)}")


def report_distance(label: str, rows: list[SummaryRow]) -> None:
    """Required flight distance of every strategy against our CUM and the limit."""
    limit = rows[0].crlb_flight_distance_m
    by_name = {r.strategy: r for r in rows}

    def metres(value: float | None) -> str:
        return "never" if value is None else f"{value:,.0f} m"

    print("required flight distance (all targets): " + ", ".join(
        f"{r.strategy} {metres(r.flight_distance_m)}" for r in rows)
          + f"; limit {metres(limit)}")
    held = [r for r in rows if r.strategy in ESTIMATORS and r.flight_distance_m is not None]
    if not held or limit is None:
        print("goal: flight distance: no estimator holds theta (MISSED)")
        return
    fastest = min(held, key=lambda r: r.flight_distance_m or math.inf)
    distance = fastest.flight_distance_m or math.inf
    cum = by_name["CUM"].flight_distance_m
    print(f"goal: {fastest.strategy} {distance:,.0f} m = {distance / limit:.2f} x limit (<= 1.2): "
          f"{_verdict(distance <= 1.2 * limit)}; shorter than our CUM at the same noise "
          f"({metres(cum)}): {_verdict(cum is None or distance < cum)}")
    if label == "paper":
        print(f"  (the paper's CUM: {PAPER_DISTANCE_M['CUM']:,} m at a noise it does not give; "
              "not a yardstick)")


def report_active(mission: Mission, workers: int, what: str) -> None:
    spec = experiments(mission, ("ML",), ("DRL",))["grid"]
    setup = active_setup(mission, "ML")
    r = simulate_active(spec, setup, workers)
    boundary = on_boundary(spec, mission)
    distance = float(r.distance_m.mean())
    share = distance / r.lawnmower_distance_m
    print(f"active search, {what} ({mission.simulation.grid}^2 targets, seed "
          f"{mission.simulation.seed}): replanned {r.replanned.mean():.1%}, fell back "
          f"{r.fell_back.mean():.1%}; flight {distance:,.0f} m ({share:.0%} of "
          f"{r.lawnmower_distance_m:,.0f} m)")
    ratio = {}
    for group, rows in (("interior", ~boundary), ("boundary", boundary), ("all", boundary | True)):
        final, lawn, bound = (float(np.nanmean(x[rows])) for x in (
            r.final_rmse_m, r.lawnmower_rmse_m, r.flown_crlb_m))
        ratio[group] = final / bound
        print(f"  {group:8} final RMSE {final:.3f} m = {final / bound:.2f} x the CRLB of the "
              f"anchors flown ({bound:.3f} m); the whole lawnmower (ML) {lawn:.3f} m")
    final, lawn = float(np.nanmean(r.final_rmse_m)), float(np.nanmean(r.lawnmower_rmse_m))
    print(f"goal: interior final error {ratio['interior']:.2f} x CRLB flown (<= 1.2): "
          f"{_verdict(ratio['interior'] <= 1.2)}; the lawnmower's accuracy (all targets) in "
          f"{share:.2f} of its distance (<= 0.5): {_verdict(final <= lawn and share <= 0.5)}")


def _scipy_ml(anchors: np.ndarray, ranges: np.ndarray, start_xy: np.ndarray) -> np.ndarray:
    """The same ML problem one estimate at a time (PL0 and the altitude 0 known)."""
    def residuals(xy: np.ndarray) -> np.ndarray:
        d = np.linalg.norm(anchors - np.array([xy[0], xy[1], 0.0]), axis=1)
        return np.log(d) - np.log(ranges)

    return np.asarray(least_squares(residuals, start_xy).x)


def speed_batch(spec: SimulationSpec, target: int, batch: int) -> float:
    """Per-estimate cost in the Monte Carlo's case; returns ML's seconds."""
    anchors = spec.waypoints_enu_m
    ranges = draw_ranges_m(spec, target)  # (batch, 121)
    sums = WeightedSums((batch,), 0.0)
    for k, a in enumerate(anchors):
        sums.add(a, ranges[:, k])
    start = sums.locate(SolverOptions()).position_enu_m
    t0 = time.perf_counter()
    fit = refine_ml(anchors, ranges, (start,), 0.0)
    ml_s = (time.perf_counter() - t0) / batch
    cum = Tracker(make_strategy("CUM"), "DRL", SolverOptions(), (batch,))
    for n in range(1, len(anchors)):
        cum.update(History(anchors[:n], ranges[:, :n]))
    t0 = time.perf_counter()
    cum.update(History(anchors, ranges))
    cum_s = (time.perf_counter() - t0) / batch
    count = min(batch, 100)
    t0 = time.perf_counter()
    for i in range(count):
        _scipy_ml(anchors, ranges[i], start[i, :2])
    scipy_s = (time.perf_counter() - t0) / count
    error = float(np.sqrt(np.mean(np.sum((fit.position_enu_m - spec.targets_enu_m[target]) ** 2,
                                         axis=1))))
    print(f"batch of {batch}, start outside the timer: ML {ml_s * 1e6:.1f} us per estimate "
          f"(RMSE {error:.2f} m); CUM's update {cum_s * 1e6:.2f} us (ML / CUM = "
          f"{ml_s / cum_s:.0f}x); scipy least_squares one at a time {scipy_s * 1e6:.0f} us "
          f"({scipy_s / ml_s:.0f}x ML)")
    return ml_s


def speed_live(spec: SimulationSpec, target: int, draws: int) -> float:
    """Per-estimate cost of a flight's update at its 121st waypoint (batch of one, start
    included), over ``draws`` noise draws; returns ML's seconds."""
    anchors = spec.waypoints_enu_m
    ranges = draw_ranges_m(spec, target)[:draws]
    n = len(anchors)
    seconds = {"ML": 0.0, "CUM": 0.0, "scipy": 0.0}
    for trial in range(-1, draws):  # trial -1 warms up (the compiled solver loads once)
        row = ranges[max(trial, 0)]
        for name in ("ML", "CUM"):
            tracker = Tracker(make_strategy(name), "DRL", SolverOptions(), ())
            for k in range(1, n):
                tracker.update(History(anchors[:k], row[:k]))
            t0 = time.perf_counter()
            tracker.update(History(anchors, row))
            seconds[name] += (time.perf_counter() - t0) if trial >= 0 else 0.0
        sums = WeightedSums((), 0.0)
        for k in range(n - 1):
            sums.add(anchors[k], row[k])
        t0 = time.perf_counter()
        sums.add(anchors[-1], row[-1])
        start = sums.locate(SolverOptions()).position_enu_m
        _scipy_ml(anchors, row, start[:2])
        seconds["scipy"] += (time.perf_counter() - t0) if trial >= 0 else 0.0
    ml_s, cum_s, scipy_s = (seconds[k] / draws for k in ("ML", "CUM", "scipy"))
    print(f"live, a batch of one at waypoint {n} (start included, {draws} draws): ML "
          f"{ml_s * 1e6:.0f} us per estimate; CUM's update {cum_s * 1e6:.0f} us (ML / CUM = "
          f"{ml_s / cum_s:.1f}x); scipy least_squares from the WLLS start {scipy_s * 1e6:.0f} us "
          f"({scipy_s / ml_s:.1f}x ML)")
    print(f"goal: live ML under 1 ms per estimate: {_verdict(ml_s < 1e-3)}")
    return ml_s


def speed(mission: Mission, batch: int, draws: int) -> None:
    spec = experiments(with_overrides(mission, {"simulation.trials": batch}), ("ML",),
                       ("DRL",))["grid"]
    target = len(spec.targets_enu_m) // 2 + 3
    # the compiled solver loads once per process (a flight pays it before its first waypoint)
    refine_ml(spec.waypoints_enu_m, draw_ranges_m(spec, target)[:2],
              (spec.targets_enu_m[target],), 0.0)
    speed_batch(spec, target, batch)
    speed_live(spec, target, draws)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--trials", type=int, default=200)
    ap.add_argument("--grid", type=int, default=11)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--smoke", action="store_true",
                    help="seconds: 4 trials on a 3 x 3 grid, small speed samples (checks the "
                         "script runs and prints its figures; they mean nothing)")
    args = ap.parse_args()
    trials, grid = (4, 3) if args.smoke else (args.trials, args.grid)
    if args.smoke:
        print("smoke run: it checks that the script runs; its figures and verdicts mean nothing")
    held_out_grid = 4 if args.smoke else HELD_OUT_GRID
    batch, draws = (50, 3) if args.smoke else (2000, 100)
    for path in MISSIONS:
        mission = with_overrides(load_mission(path), {
            "simulation.trials": trials, "simulation.grid": grid,
            "simulation.targets": "grid", "localization.reference": "DRL"})
        c = mission.radio.channel()
        print(f"\n== {path}: sigma {c.shadowing_sigma_db:g} dB, h {mission.flight.altitude_m:g} m,"
              f" {trials} trials x {grid}^2 targets ==")
        t0 = time.perf_counter()
        spec = experiments(mission, STRATEGIES, ("DRL",))["grid"]
        result = simulate(spec, args.workers)
        loc = mission.localization
        report_accuracy(result, on_boundary(spec, mission))
        report_distance(mission.name, summarize(result, "grid", loc.threshold_m,
                                                loc.reliability_beta_m))
        report_active(mission, args.workers, "this grid")
        held_out = with_overrides(mission, {
            "simulation.grid": held_out_grid,
            "simulation.seed": mission.simulation.seed + HELD_OUT_SEED_OFFSET})
        report_active(held_out, args.workers, "held out")
        speed(mission, batch, draws)
        print(f"({time.perf_counter() - t0:.0f} s)")


if __name__ == "__main__":
    main()
