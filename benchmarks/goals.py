"""Issue 7's goals beside the paper's Table I, at the paper's parameters (missions/paper.yaml) and
at field-like ones (missions/field.yaml: sigma 4 dB, h 30 m). Prints figures, not a test.

    python benchmarks/goals.py [--trials 200] [--grid 11] [--workers 2]

Per mission, on the target grid (DRL where a reference matters):
1. Long-term RMSE and required flight distance of CUM (the paper's best) and the estimators
   (WLLS, ML, ML-PL0, HYBRID), with the CRLB of the full anchor set and the flight-distance limit.
   Goals: the best estimator's long-term RMSE within 1.1x the CRLB; its required flight
   distance within 1.2x the limit, and at the paper's parameters below the paper's CUM (960 m).
2. The active search with the mission's search section and primary ML. Goals: final error
   within 1.2x the CRLB of the anchors flown; the lawnmower's final accuracy (same estimator and
   noise) in at most half the lawnmower's flight distance.
3. Speed: ML refinement of all 121 anchors per estimate (goal under 1 ms), against the CUM LLS
   solve from running sums and scipy.optimize.least_squares, all measured in this run.
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np
from reproduce_table1 import PAPER_ACCURACY_M, PAPER_DISTANCE_M
from scipy.optimize import least_squares

from companion.config import Mission, load_mission, with_overrides
from companion.localization import History, SolverOptions, Tracker, make_strategy
from companion.localization.ml import refine_ml
from companion.localization.wlls import WeightedSums
from companion.simulate.active import simulate_active
from companion.simulate.job import active_setup, experiments
from companion.simulate.monte_carlo import draw_ranges_m, simulate
from companion.simulate.output import SummaryRow, summarize

MISSIONS = ("missions/paper.yaml", "missions/field.yaml")
STRATEGIES = ("CUM", "WLLS", "ML", "ML-PL0", "HYBRID")
ESTIMATORS = ("WLLS", "ML", "ML-PL0", "HYBRID")


def _verdict(ok: bool) -> str:
    return "met" if ok else "MISSED"


def fixed_pattern(mission: Mission, workers: int) -> list[SummaryRow]:
    """Table I rows of CUM and the estimators on the grid (DRL)."""
    spec = experiments(mission, STRATEGIES, ("DRL",))["grid"]
    loc = mission.localization
    return summarize(simulate(spec, workers), "grid", loc.threshold_m, loc.reliability_beta_m)


def report_fixed(label: str, rows: list[SummaryRow]) -> None:
    print(f"{'strategy':8} {'accuracy (m)':>12} {'paper':>7} {'x CRLB':>7} {'flight dist (m)':>15}"
          f" {'paper':>6} {'x limit':>7}")
    crlb, limit = rows[0].crlb_m, rows[0].crlb_flight_distance_m
    for r in rows:
        paper_acc = PAPER_ACCURACY_M.get(r.strategy) if label == "paper" else None
        paper_dist = PAPER_DISTANCE_M.get(r.strategy) if label == "paper" else None
        dist = "-" if r.flight_distance_m is None else f"{r.flight_distance_m:,.0f}"
        ratio = ("-" if r.flight_distance_m is None or not limit
                 else f"{r.flight_distance_m / limit:.2f}")
        print(f"{r.strategy:8} {r.long_term_rmse_m:12.3f} "
              f"{'' if paper_acc is None else f'{paper_acc:.3f}':>7} "
              f"{r.long_term_rmse_m / crlb:7.2f} {dist:>15} "
              f"{'' if paper_dist is None else f'{paper_dist:,}':>6} {ratio:>7}")
    print(f"CRLB of all anchors {crlb:.3f} m (PL0 unknown {rows[0].crlb_unknown_pl0_m:.3f} m); "
          f"flight-distance limit "
          f"{'-' if limit is None else f'{limit:,.0f} m'}")
    best = min((r for r in rows if r.strategy in ESTIMATORS), key=lambda r: r.long_term_rmse_m)
    print(f"goal: best estimator ({best.strategy}) long-term RMSE {best.long_term_rmse_m:.3f} m ="
          f" {best.long_term_rmse_m / crlb:.2f} x CRLB (<= 1.1): "
          f"{_verdict(best.long_term_rmse_m <= 1.1 * crlb)}")
    held = [r for r in rows if r.strategy in ESTIMATORS and r.flight_distance_m is not None]
    if not held or limit is None:
        print("goal: flight distance: no estimator holds theta (MISSED)")
        return
    fastest = min(held, key=lambda r: r.flight_distance_m or math.inf)
    assert fastest.flight_distance_m is not None
    ratio = fastest.flight_distance_m / limit
    print(f"goal: required flight distance ({fastest.strategy}) {fastest.flight_distance_m:,.0f}"
          f" m = {ratio:.2f} x limit (<= 1.2): {_verdict(ratio <= 1.2)}")
    if label == "paper":
        cum = PAPER_DISTANCE_M["CUM"] or 0
        print(f"goal: below the paper's best (CUM, {cum} m): "
              f"{_verdict(fastest.flight_distance_m < cum)}")


def report_active(mission: Mission, workers: int) -> None:
    spec = experiments(mission, ("ML",), ("DRL",))["grid"]
    setup = active_setup(mission, "ML")
    r = simulate_active(spec, setup, workers)
    final, lawn, bound = (float(np.nanmean(x)) for x in (r.final_rmse_m, r.lawnmower_rmse_m,
                                                          r.flown_crlb_m))
    distance = float(r.distance_m.mean())
    s = setup.search
    print(f"active search (trigger {s.trigger_error_m:g} m, 2 x {s.leg_points} waypoints, "
          f"{s.uncertainty_sigmas:g} sigma legs, fallback x{s.fallback_factor:g}): replanned "
          f"{r.replanned.mean():.1%}, fell back {r.fell_back.mean():.1%}")
    print(f"  final RMSE {final:.3f} m, CRLB of the anchors flown {bound:.3f} m, lawnmower "
          f"(ML) {lawn:.3f} m; flight {distance:,.0f} m of the lawnmower's "
          f"{r.lawnmower_distance_m:,.0f} m")
    print(f"goal: final error {final / bound:.2f} x CRLB flown (<= 1.2): "
          f"{_verdict(final <= 1.2 * bound)}")
    share = distance / r.lawnmower_distance_m
    print(f"goal: lawnmower accuracy ({final:.3f} <= {lawn:.3f} m) in {share:.2f} of its "
          f"distance (<= 0.5): {_verdict(final <= lawn and share <= 0.5)}")


def speed(mission: Mission, batch: int = 2000) -> None:
    """Per-estimate cost with all 121 anchors: batched ML, CUM from running sums, scipy."""
    spec = experiments(with_overrides(mission, {"simulation.trials": batch}), ("ML",),
                       ("DRL",))["grid"]
    anchors = spec.waypoints_enu_m
    target = spec.targets_enu_m[len(spec.targets_enu_m) // 2 + 3]
    ranges = draw_ranges_m(spec, len(spec.targets_enu_m) // 2 + 3)  # (batch, 121)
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

    def residuals(xy: np.ndarray, rho: np.ndarray) -> np.ndarray:
        d = np.linalg.norm(anchors - np.array([xy[0], xy[1], 0.0]), axis=1)
        return np.log(d) - np.log(rho)

    count = 100
    t0 = time.perf_counter()
    for i in range(count):
        least_squares(residuals, start[i, :2], args=(ranges[i],))
    scipy_s = (time.perf_counter() - t0) / count
    error = float(np.sqrt(np.mean(np.sum((fit.position_enu_m - target) ** 2, axis=1))))
    print(f"ML refinement of 121 anchors: {ml_s * 1e6:.1f} us per estimate (batch {batch}, "
          f"RMSE {error:.2f} m); CUM LLS solve {cum_s * 1e6:.2f} us (ML / CUM = "
          f"{ml_s / cum_s:.0f}x); scipy least_squares {scipy_s * 1e6:.0f} us "
          f"({scipy_s / ml_s:.0f}x the batched ML)")
    print(f"goal: ML under 1 ms per estimate: {_verdict(ml_s < 1e-3)}")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--trials", type=int, default=200)
    ap.add_argument("--grid", type=int, default=11)
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()
    for path in MISSIONS:
        mission = with_overrides(load_mission(path), {
            "simulation.trials": args.trials, "simulation.grid": args.grid,
            "simulation.targets": "grid", "localization.reference": "DRL"})
        label = mission.name
        c = mission.radio.channel()
        print(f"\n== {path}: sigma {c.shadowing_sigma_db:g} dB, h {mission.flight.altitude_m:g} m,"
              f" {args.trials} trials x {args.grid}^2 targets ==")
        t0 = time.perf_counter()
        report_fixed(label, fixed_pattern(mission, args.workers))
        report_active(mission, args.workers)
        speed(mission)
        print(f"({time.perf_counter() - t0:.0f} s)")


if __name__ == "__main__":
    main()
