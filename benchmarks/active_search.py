"""The active search's settings compared on the grid they were tuned on, and the chosen defaults
on targets and noise they were not tuned on: the tables of docs/search.md.

    python benchmarks/active_search.py [--grid 6] [--trials 60] [--workers 2] [--smoke]
    python benchmarks/active_search.py --realistic [--grid 5] [--trials 12] [--smoke]

Base mission missions/field.yaml (sigma 4 dB, h 30 m, primary ML). Each row flies the same
targets on the same lawnmower noise, so rows differ only by their search settings. The held-out
row evaluates missions/field.yaml's own settings on a 10 x 10 grid (targets every 33.3 m, off
the tuning grid and the flight lines) with another seed.
"""

from __future__ import annotations

import argparse
import dataclasses
import time

import numpy as np
from goals import on_boundary

from companion.config import Mission, load_mission, with_overrides
from companion.simulate import experiments
from companion.simulate.active import simulate_active
from companion.simulate.job import active_setup

BASE = "missions/field.yaml"
SETTINGS: tuple[tuple[float, int, float, float], ...] = (
    (30.0, 5, 3.0, 2.0), (25.0, 21, 3.0, 2.0), (22.0, 41, 3.0, 2.0), (25.0, 41, 4.0, 1.0),
    (35.0, 41, 4.0, 1.0), (45.0, 41, 4.0, 1.0))
"""(trigger_error_m, leg_points, uncertainty_sigmas, fallback_factor); the last is the default.
The trigger is compared with the 95 % radius (before issue 16, with the CRLB's RMS: 25 m then
re-planned about where 45 m does now)."""
HELD_OUT_GRID = 10
HELD_OUT_SEED = 1001
REALISTIC = "missions/realistic.yaml"
REALISTIC_TRIGGERS_M = (25.0, 40.0, 60.0)
"""search.trigger_error_m of the realistic comparison: the mission's, and looser ones."""


def row(mission: Mission, workers: int, label: str) -> str:
    """One table row: the search's settings and what it achieved, averaged over targets."""
    spec = experiments(mission, ("ML",), ("DRL",))["grid"]
    r = simulate_active(spec, active_setup(mission, "ML"), workers)
    s = mission.search
    final, bound, lawn = (float(np.nanmean(x)) for x in (r.final_rmse_m, r.flown_crlb_m,
                                                          r.lawnmower_rmse_m))
    inside = ~on_boundary(spec, mission)
    interior = float(np.nanmean(r.final_rmse_m[inside]) / np.nanmean(r.flown_crlb_m[inside]))
    return (f"| {label} | {s.trigger_error_m:g} | 2 x {s.leg_points} | "
            f"{s.uncertainty_sigmas:g} | {s.fallback_factor:g} | {final:.2f} | {bound:.2f} | "
            f"{interior:.2f}x | {lawn:.2f} | {r.distance_m.mean():,.0f} | "
            f"{r.replanned.mean():.0%} | {r.fell_back.mean():.0%} |")


def realistic(trials: int, grid: int, workers: int, smoke: bool) -> None:
    """The active search against the lawnmower on missions/realistic.yaml (module docstring)."""
    base = with_overrides(load_mission(REALISTIC), {
        "simulation.trials": trials, "simulation.grid": grid, "simulation.targets": "grid",
        "search.mode": "active", **({"localization.bin_m": 30} if smoke else {})})
    full = experiments(base, ("ML-CH",), ("DRL",))["grid"]
    interior = ~on_boundary(full, base)
    spec = dataclasses.replace(full, targets_enu_m=full.targets_enu_m[interior][:1 if smoke
                                                                               else None])
    theta = base.localization.threshold_m
    budget = float(spec.distance_m[-1])
    print(f"{REALISTIC}: ML-CH primary, {trials} trials x {len(spec.targets_enu_m)} interior "
          f"targets of a {grid} x {grid} grid, seed {base.simulation.seed}, "
          f"{len(spec.anchors_enu_m)} bins of {base.localization.bin_m:g} m, budget "
          f"{budget:,.0f} m (the whole lawnmower); metres, averaged over targets")
    print(f"| trigger (m) | flown | final RMSE | median error | lawnmower cut at the same "
          f"distance | distance to theta {theta:g} m | reached theta | flight | replanned | "
          f"outside | fell back |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    lawn_row = ""
    for trigger in REALISTIC_TRIGGERS_M[:1] if smoke else REALISTIC_TRIGGERS_M:
        mission = with_overrides(base, {"search.trigger_error_m": trigger})
        t0 = time.perf_counter()
        r = simulate_active(spec, active_setup(mission, "ML-CH", budget), workers)
        print(f"| {trigger:g} | active search | {np.nanmean(r.final_rmse_m):.1f} | "
              f"{np.nanmean(r.final_median_m):.1f} | "
              f"{np.nanmean(r.lawnmower_at_distance_rmse_m):.1f} | "
              f"{np.nanmean(r.theta_distance_m):,.0f} | {r.theta_reached.mean():.0%} | "
              f"{r.distance_m.mean():,.0f} | {r.replanned.mean():.0%} | {r.outside.mean():.0%} "
              f"| {r.fell_back.mean():.0%} | ({time.perf_counter() - t0:.0f} s)", flush=True)
        lawn_row = (f"| - | lawnmower | {np.nanmean(r.lawnmower_rmse_m):.1f} | "
                    f"{np.nanmean(r.lawnmower_median_m):.1f} | - | "
                    f"{np.nanmean(r.lawnmower_theta_distance_m):,.0f} | "
                    f"{r.lawnmower_theta_reached.mean():.0%} | {r.lawnmower_distance_m:,.0f} | "
                    f"- | - | - |")
    print(lawn_row)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--grid", type=int, help="default 6 (5 with --realistic)")
    ap.add_argument("--trials", type=int, help="default 60 (12 with --realistic)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--smoke", action="store_true",
                    help="seconds: 3 trials on a 3 x 3 grid (checks the script runs)")
    ap.add_argument("--realistic", action="store_true",
                    help="the active search against the lawnmower on missions/realistic.yaml "
                         "(ML-CH, continuous sampling); default 12 trials on a 5 x 5 grid")
    args = ap.parse_args()
    if args.realistic:
        trials = 2 if args.smoke else (args.trials or 12)
        grid = 3 if args.smoke else (args.grid or 5)
        realistic(trials, grid, 1 if args.smoke else args.workers, args.smoke)
        return
    trials, grid, held_out_grid = (3, 3, 3) if args.smoke else (args.trials or 60,
                                                                  args.grid or 6, HELD_OUT_GRID)
    base = with_overrides(load_mission(BASE), {
        "simulation.trials": trials, "simulation.grid": grid, "simulation.targets": "grid",
        "search.mode": "active"})
    t0 = time.perf_counter()
    print(f"{BASE}: sigma {base.radio.shadowing_sigma_db:g} dB, h {base.flight.altitude_m:g} m, "
          f"primary ML, {trials} trials; metres, averaged over targets")
    print("| targets | trigger (m) | legs | sigmas | fallback | final RMSE | CRLB flown | "
          "interior: final / CRLB flown | lawnmower ML | flight | replanned | fell back |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for trigger, points, sigmas, fallback in SETTINGS:
        mission = with_overrides(base, {
            "search.trigger_error_m": trigger, "search.leg_points": points,
            "search.uncertainty_sigmas": sigmas, "search.fallback_factor": fallback})
        print(row(mission, args.workers, f"{grid} x {grid}, seed {base.simulation.seed}"),
              flush=True)
    held_out = with_overrides(base, {"simulation.grid": held_out_grid,
                                     "simulation.seed": HELD_OUT_SEED})
    print(row(held_out, args.workers, f"held out: {held_out_grid} x {held_out_grid}, seed "
                                      f"{HELD_OUT_SEED}"))
    print(f"({time.perf_counter() - t0:.0f} s)")


if __name__ == "__main__":
    main()
