"""``companion sweep``: parameter studies on Dask distributed (a LocalCluster by default)."""

from __future__ import annotations

import argparse
import os
from pathlib import Path

from companion.errors import ConfigError

NAME = "sweep"
HELP = "run a parameter sweep (grid of simulate runs) on Dask distributed"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("sweep", help="sweep YAML file, e.g. "
                                      "missions/sweeps/srl_drl_sigma_altitude.yaml")
    parser.add_argument("--scheduler", help="a running Dask scheduler, e.g. tcp://host:8786 "
                                            "(default: a LocalCluster on this machine)")
    parser.add_argument("--workers", type=int, default=min(2, os.cpu_count() or 1),
                        help="LocalCluster worker processes (default: up to 2)")
    parser.add_argument("--out", default="out/sweep", help="output directory")
    parser.add_argument("--resume", action="store_true",
                        help="continue an interrupted sweep: run only the missing points")


def run(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from companion.sweep.figures import write_sweep_figures
    from companion.sweep.run import RESULTS, run_sweep
    from companion.sweep.spec import load_sweep

    if args.workers < 1:
        raise ConfigError("--workers", "must be >= 1")
    sweep = load_sweep(args.sweep)
    out = Path(args.out)
    with tqdm(total=len(sweep.points), desc="sweep", unit="point", disable=None) as bar:
        def on_point(point: object, error: str | None) -> None:
            bar.update(1)
            if error:
                tqdm.write(f"point {getattr(point, 'point_id', point)} failed: {error}")

        outcome = run_sweep(sweep, out, workers=args.workers, scheduler=args.scheduler,
                            resume=args.resume, on_point=on_point)
    files = write_sweep_figures(out / RESULTS, out) if (out / RESULTS).exists() else []
    print(f"{len(sweep.points)} points: {outcome.ran} run, {outcome.skipped} already done, "
          f"{len(outcome.failed)} failed")
    print("wrote " + ", ".join(str(p) for p in [out / RESULTS, *files]))
    return 1 if outcome.failed else 0
