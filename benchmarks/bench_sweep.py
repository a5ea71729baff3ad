"""Sweep scaling on this machine: the same 16-point sweep with 1 and with 2 LocalCluster
workers (goal: speed-up >= 1.7x), and the per-task overhead of the cluster against calling the
simulate core directly.

    python benchmarks/bench_sweep.py [--trials 300]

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


def sweep_file(directory: Path, trials: int) -> Path:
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
  radio.shadowing_sigma_db: [0.5, 1, 2, 4]
  flight.altitude_m: [10, 20, 30, 40]
""")
    return path


def timed_sweep(path: Path, workers: int) -> float:
    with tempfile.TemporaryDirectory() as out:
        t0 = time.perf_counter()
        outcome = run_sweep(load_sweep(path), Path(out), workers=workers)
        elapsed = time.perf_counter() - t0
    if outcome.ran != 16 or outcome.failed:
        raise RuntimeError(f"sweep incomplete: {outcome}")
    return elapsed


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--trials", type=int, default=300)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        path = sweep_file(Path(tmp), args.trials)
        sweep = load_sweep(path)
        t0 = time.perf_counter()
        for point in sweep.points:
            run_point(point_mission(sweep, point), sweep.strategies, sweep.references)
        direct = time.perf_counter() - t0
        one = timed_sweep(path, 1)
        two = timed_sweep(path, 2)
    print(f"16 points, {args.trials} trials x 36 targets each: direct calls {direct:.1f} s, "
          f"1 worker {one:.1f} s, 2 workers {two:.1f} s")
    print(f"speed-up 2 vs 1 worker: {one / two:.2f}x (goal >= 1.7x); cluster overhead per task "
          f"(1 worker, cluster start included): {(one - direct) / 16 * 1e3:.0f} ms")


if __name__ == "__main__":
    main()
