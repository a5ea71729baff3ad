"""Sweep scaling on this machine: the same 16-point sweep (4 sigmas x 4 altitudes) with 1 and
with 2 LocalCluster workers (goal: speed-up >= 1.7x), the speed-up against calling the simulate
core directly in one process, and the per-task overhead of the cluster.

    python benchmarks/bench_sweep.py [--trials 300] [--smoke]

With 300 trials a point takes about 4 s, long enough that the cluster's fixed costs do not
dominate; at 100 trials (about 2 s a point) the measured speed-up was lower (1.36x once).
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from companion.sweep.run import run_point, run_sweep
from companion.sweep.spec import load_sweep, point_mission

REPO = Path(__file__).resolve().parents[1]


SIGMAS_DB = (0.5, 1, 2, 4)
ALTITUDES_M = (10, 20, 30, 40)


def sweep_file(directory: Path, trials: int, sigmas_db: tuple[float, ...] = SIGMAS_DB,
               altitudes_m: tuple[float, ...] = ALTITUDES_M) -> Path:
    path = directory / "bench_sweep.yaml"
    path.write_text(f"""
base: {REPO / "missions" / "paper.yaml"}
strategies: [CUM, CHLM, CLS, FML]
references: [SRL, DRL]
overrides:
  simulation.trials: {trials}
  simulation.grid: 6
  simulation.targets: grid
axes:
  radio.shadowing_sigma_db: {list(sigmas_db)}
  flight.altitude_m: {list(altitudes_m)}
""")
    return path


def timed_sweep(path: Path, workers: int) -> float:
    with tempfile.TemporaryDirectory() as out:
        t0 = time.perf_counter()
        sweep = load_sweep(path)
        outcome = run_sweep(sweep, Path(out), workers=workers)
        elapsed = time.perf_counter() - t0
    if outcome.ran != len(sweep.points) or outcome.failed:
        raise RuntimeError(f"sweep incomplete: {outcome}")
    return elapsed


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--trials", type=int, default=300)
    ap.add_argument("--smoke", action="store_true",
                    help="2 points of 2 trials (checks the script runs; the cluster's fixed "
                         "costs then dominate, so the speed-up means nothing)")
    args = ap.parse_args()
    axes = ((1.0,), (20.0, 30.0)) if args.smoke else (SIGMAS_DB, ALTITUDES_M)
    trials = 2 if args.smoke else args.trials
    if args.smoke:
        print("smoke run: it checks that the script runs; its figures and verdicts mean nothing")
    with tempfile.TemporaryDirectory() as tmp:
        path = sweep_file(Path(tmp), trials, *axes)
        sweep = load_sweep(path)
        t0 = time.perf_counter()
        for point in sweep.points:
            run_point(point_mission(sweep, point), sweep.strategies, sweep.references)
        direct = time.perf_counter() - t0
        one = timed_sweep(path, 1)
        two = timed_sweep(path, 2)
    points = len(sweep.points)
    print(f"{points} points, {trials} trials x 36 targets each: direct calls {direct:.1f} s, "
          f"1 worker {one:.1f} s, 2 workers {two:.1f} s")
    print(f"speed-up of 2 workers against direct calls in one process: {direct / two:.2f}x "
          f"(what a user gains); against a 1-worker cluster: {one / two:.2f}x (goal >= 1.7x); "
          f"cluster overhead per task (1 worker, cluster start included): "
          f"{(one - direct) / points * 1e3:.0f} ms")


if __name__ == "__main__":
    main()
