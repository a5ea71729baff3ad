"""Sweep the paper's open parameters (UAV altitude, shadowing sigma) and score each pair against
Table I of Kwon & Guvenc, for docs/reproduction.md.

    python benchmarks/reproduce_table1.py [--trials 200] [--degenerate min_norm] [--smoke]

Prints, per (altitude, sigma), our long-term RMSE of the paper's eight strategies (DRL, 11 x 11
grid) and the mean absolute log-ratio to the paper's accuracy column (0 = a perfect match). The
solver is the default one (collinear sets: no fix) unless ``--degenerate min_norm``.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import time

import numpy as np

from companion.config import load_mission, with_overrides
from companion.localization.strategies import PAPER_STRATEGIES
from companion.simulate.job import experiments
from companion.simulate.monte_carlo import simulate
from companion.simulate.output import summarize

PAPER_ACCURACY_M = {"CON": 21.4659, "CON-I": 21.5849, "CON-II": 17.965, "CUM": 13.115,
                    "FML": 12.283, "FMLM": 14.1351, "CHLM": 14.332, "CLS": 1.067}
PAPER_DISTANCE_M = {"CON": None, "CON-I": None, "CON-II": 2580, "CUM": 960, "FML": 2880,
                    "FMLM": None, "CHLM": 1530, "CLS": 3300}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--mission", default="missions/paper.yaml")
    ap.add_argument("--trials", type=int, default=200)
    ap.add_argument("--altitudes", default="5,10,20,40")
    ap.add_argument("--sigmas", default="0.1,0.25,0.5,1,2")
    ap.add_argument("--degenerate", default="no_fix", choices=["no_fix", "min_norm"])
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--grid-offset-m", type=float, default=0.0,
                    help="shift every target east and north, e.g. 15 to put them between lines")
    ap.add_argument("--grid", type=int, default=11, help="targets per side of the grid")
    ap.add_argument("--smoke", action="store_true",
                    help="seconds: 2 trials, a 3 x 3 grid, one pair (checks the script runs)")
    args = ap.parse_args()
    if args.smoke:
        args.trials, args.grid, args.altitudes, args.sigmas = 2, 3, "20", "0.1"
    base = load_mission(args.mission)
    names = list(PAPER_STRATEGIES)
    print(f"degenerate={args.degenerate} trials={args.trials} grid {args.grid}^2, offset "
          f"{args.grid_offset_m:g} m; long-term RMSE (m) per strategy, DRL")
    print(f"{'alt':>5} {'sigma':>5} " + " ".join(f"{n:>8}" for n in names) + "  score")
    print(f"{'paper':>11} " + " ".join(f"{PAPER_ACCURACY_M[n]:8.2f}" for n in names))
    for alt in (float(a) for a in args.altitudes.split(",")):
        for sigma in (float(s) for s in args.sigmas.split(",")):
            mission = with_overrides(base, {
                "flight.altitude_m": alt, "radio.shadowing_sigma_db": sigma,
                "simulation.trials": args.trials, "simulation.targets": "grid",
                "simulation.grid": args.grid,
                "localization.degenerate": args.degenerate})
            t0 = time.perf_counter()
            spec = experiments(mission, tuple(names), ("DRL",))["grid"]
            shifted = spec.targets_enu_m + np.array([args.grid_offset_m, args.grid_offset_m, 0.0])
            spec = dataclasses.replace(spec, targets_enu_m=shifted)
            rows = summarize(simulate(spec, args.workers), "grid",
                             mission.localization.threshold_m,
                             mission.localization.reliability_beta_m)
            acc = {r.strategy: r.long_term_rmse_m for r in rows}
            score = sum(abs(math.log(acc[n] / PAPER_ACCURACY_M[n])) for n in names) / len(names)
            print(f"{alt:5g} {sigma:5g} " + " ".join(f"{acc[n]:8.2f}" for n in names)
                  + f"  {score:.3f}  ({time.perf_counter() - t0:.0f} s)", flush=True)


if __name__ == "__main__":
    main()
