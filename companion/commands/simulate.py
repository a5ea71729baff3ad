"""``companion simulate``: Monte Carlo evaluation of the strategies (Table I, Figs. 4-6)."""

from __future__ import annotations

import argparse
import os
import signal
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Any

from companion.errors import ConfigError, TerminatedError

if TYPE_CHECKING:
    from tqdm import tqdm

NAME = "simulate"
HELP = "Monte Carlo evaluation of the strategies (the paper's Table I and Figs. 4-6)"


def add_arguments(sim: argparse.ArgumentParser) -> None:
    sim.add_argument("mission", help="mission YAML file, e.g. missions/paper.yaml")
    sim.add_argument("--trials", type=int, help="Monte Carlo trials per target")
    sim.add_argument("--grid", type=int, help="targets per side of the target grid")
    sim.add_argument("--targets", choices=["fixed", "grid", "both"])
    sim.add_argument("--sigma", type=float, help="shadowing sigma, dB")
    sim.add_argument("--altitude", type=float, help="flight altitude, metres")
    sim.add_argument("--strategies",
                     help="comma-separated, or 'all' (every registered one: WLLS, ML-PL0, "
                          "HYBRID and most of all ML-CH take minutes); default: the paper's "
                          "eight, ML and localization.strategy")
    sim.add_argument("--references", default="all", help="SRL, DRL or all")
    sim.add_argument("--degenerate", choices=["no_fix", "min_norm"],
                     help="collinear anchor sets: no fix (default) or paper-literal min-norm")
    sim.add_argument("--search", choices=["lawnmower", "active"],
                     help="also evaluate the active search (overrides search.mode; "
                          "docs/search.md)")
    sim.add_argument("--primary", help="the active search's estimator, ML, ML-PL0 or ML-CH "
                                       "(default: localization.strategy)")
    sim.add_argument("--sample-rate", type=float, metavar="HZ",
                     help="readings a second along the path (overrides radio.sample_rate_hz; "
                          "0: one per waypoint; docs/sampling.md)")
    sim.add_argument("--readings-per-bin", type=int, metavar="K",
                     help="with continuous sampling, read only K evenly spaced readings of each "
                          "bin (default: every reading; docs/sampling.md)")
    sim.add_argument("--seed", type=int)
    sim.add_argument("--workers", type=int, default=min(2, os.cpu_count() or 1),
                     help="worker processes (default: up to 2)")
    sim.add_argument("--out", default="out/simulate", help="output directory")
    sim.add_argument("--no-figures", action="store_true", help="write the CSV files only")


def run(args: argparse.Namespace) -> int:
    started_s = time.monotonic()
    from tqdm import tqdm

    from companion.choices import names
    from companion.config import load_mission, with_overrides
    from companion.localization import REFERENCES, STRATEGIES
    from companion.simulate.job import default_strategies, run_simulate_job

    overrides: dict[str, Any] = {
        key: value for key, value in {
            "simulation.trials": args.trials,
            "simulation.grid": args.grid,
            "simulation.targets": args.targets,
            "simulation.seed": args.seed,
            "radio.shadowing_sigma_db": args.sigma,
            "flight.altitude_m": args.altitude,
            "localization.degenerate": args.degenerate,
            "search.mode": args.search,
            "radio.sample_rate_hz": args.sample_rate,
        }.items() if value is not None
    }
    mission = with_overrides(load_mission(args.mission), overrides)
    strategies = (default_strategies(mission) if args.strategies is None
                  else names(args.strategies, list(STRATEGIES), "--strategies"))
    chosen = names(args.references, REFERENCES, "--references")
    references = tuple(r for r in REFERENCES if r in chosen)
    if args.workers < 1:
        raise ConfigError("--workers", "must be >= 1")
    if args.readings_per_bin is not None and args.readings_per_bin < 1:
        raise ConfigError("--readings-per-bin", f"must be >= 1, got {args.readings_per_bin}")
    with (tqdm(total=1, desc="simulate", unit="chunk", disable=None, leave=False) as bar,
          _sigterm_as_error(started_s, bar)):
        def on_chunk(done: int, total: int) -> None:
            bar.total = total
            bar.update(done - bar.n)

        job = run_simulate_job(mission, Path(args.out), strategies, references, args.workers,
                               on_chunk, figures=not args.no_figures, primary=args.primary,
                               readings_per_bin=args.readings_per_bin)
    print(job.table)
    print("wrote " + ", ".join(str(p) for p in job.files))
    print(f"simulate: {len(strategies)} strategies x {len(references)} references in "
          f"{time.monotonic() - started_s:.1f} s wall time on {args.workers} worker(s)")
    return 0


@contextmanager
def _sigterm_as_error(started_s: float, bar: tqdm[Any]) -> Iterator[None]:
    """SIGTERM (a time limit, ``timeout``, a kill) raises :class:`TerminatedError` saying how
    long the run went and how many chunks it finished, instead of a silent exit; the previous
    handler is restored after."""

    def stopped(signum: int, _: object) -> None:
        done = (f"{bar.n} of {bar.total} chunks done" if bar.n
                else "before its first chunk was done")
        raise TerminatedError(
            f"companion simulate was stopped by {signal.Signals(signum).name} after "
            f"{time.monotonic() - started_s:.0f} s, {done} (a time limit or a kill from "
            f"outside); nothing was written")

    if threading.current_thread() is not threading.main_thread():
        yield  # only the main thread can take a signal
        return
    previous = signal.signal(signal.SIGTERM, stopped)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)
