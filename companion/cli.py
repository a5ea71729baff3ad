"""The ``companion`` command line: parse arguments, call one job function, and turn every
:class:`~companion.errors.CompanionError` into one line on stderr and an exit code."""

from __future__ import annotations

import argparse
import logging
import os
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from companion.config import load_mission, with_overrides
from companion.errors import CompanionError, ConfigError
from companion.localization import REFERENCES, STRATEGIES

log = logging.getLogger(__name__)

DEFAULT_STUB_HOME = (35.7275, -78.6960, 0.0)
"""Where --sitl-stub puts the vehicle when the mission's origin is its home (NC State, Raleigh)."""


def _names(value: str, known: Sequence[str], flag: str) -> tuple[str, ...]:
    """A comma-separated list checked against ``known`` ("all" for every one)."""
    if value.strip().lower() == "all":
        return tuple(known)
    names = tuple(v.strip() for v in value.split(",") if v.strip())
    lookup = {k.upper(): k for k in known}
    unknown = [n for n in names if n.upper() not in lookup]
    if unknown or not names:
        raise ConfigError(flag, f"unknown {', '.join(unknown) or 'empty list'}; "
                                f"use 'all' or a list of {', '.join(known)}")
    return tuple(lookup[n.upper()] for n in names)


def _simulate(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from companion.simulate_job import run_simulate_job

    overrides: dict[str, Any] = {
        key: value for key, value in {
            "simulation.trials": args.trials,
            "simulation.grid": args.grid,
            "simulation.targets": args.targets,
            "simulation.seed": args.seed,
            "radio.shadowing_sigma_db": args.sigma,
            "flight.altitude_m": args.altitude,
            "localization.degenerate": args.degenerate,
        }.items() if value is not None
    }
    mission = with_overrides(load_mission(args.mission), overrides)
    strategies = _names(args.strategies, list(STRATEGIES), "--strategies")
    chosen = _names(args.references, REFERENCES, "--references")
    references = tuple(r for r in REFERENCES if r in chosen)
    if args.workers < 1:
        raise ConfigError("--workers", "must be >= 1")
    with tqdm(total=1, desc="simulate", unit="chunk", disable=None, leave=False) as bar:
        def on_chunk(done: int, total: int) -> None:
            bar.total = total
            bar.update(done - bar.n)

        job = run_simulate_job(mission, Path(args.out), strategies, references, args.workers,
                               on_chunk, figures=not args.no_figures)
    print(job.table)
    print("wrote " + ", ".join(str(p) for p in job.files))
    return 0


def _fly(args: argparse.Namespace) -> int:
    import asyncio

    from companion.flight.runner import FlightOptions, fly
    from companion.flight.stub_process import StubProcess
    from companion.flight.summary import format_flight_summary

    mission = load_mission(args.mission)
    loc = mission.localization
    strategy = _names(args.strategy or loc.strategy, list(STRATEGIES), "--strategy")
    reference = _names(args.reference or loc.reference, REFERENCES, "--reference")
    if len(strategy) != 1 or len(reference) != 1:
        raise ConfigError("--strategy", "name one primary strategy and one reference")
    if args.radio:
        mission = with_overrides(mission, {"radio.driver": args.radio})
    log_path = Path(args.log) if args.log else Path("out") / "flights" / (
        f"{mission.name}-{time.strftime('%Y%m%d-%H%M%S')}.jsonl")

    async def run() -> int:
        url = args.connect
        if args.sitl_stub:
            o = mission.origin
            stub = StubProcess(*DEFAULT_STUB_HOME if o.lat_deg is None or o.lon_deg is None
                               else (o.lat_deg, o.lon_deg, o.alt_m), speedup=args.speedup)
            url = stub.url
            with stub:
                summary = await fly(mission, _options(url), print)
        else:
            summary = await fly(mission, _options(url), print)
        print(format_flight_summary(summary))
        return 0

    def _options(url: str) -> FlightOptions:
        return FlightOptions(url=url, log_path=log_path, strategy=strategy[0],
                             reference="SRL" if reference[0] == "SRL" else "DRL",
                             control=args.control)

    return asyncio.run(run())


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of every subcommand."""
    parser = argparse.ArgumentParser(prog="companion", description=__doc__)
    parser.add_argument("-v", "--verbose", action="store_true", help="log debug messages")
    sub = parser.add_subparsers(dest="command", required=True)

    sim = sub.add_parser("simulate", help="Monte Carlo evaluation of the strategies (the paper's "
                                          "Table I and Figs. 4-6)")
    sim.add_argument("mission", help="mission YAML file, e.g. missions/paper.yaml")
    sim.add_argument("--trials", type=int, help="Monte Carlo trials per target")
    sim.add_argument("--grid", type=int, help="targets per side of the target grid")
    sim.add_argument("--targets", choices=["fixed", "grid", "both"])
    sim.add_argument("--sigma", type=float, help="shadowing sigma, dB")
    sim.add_argument("--altitude", type=float, help="flight altitude, metres")
    sim.add_argument("--strategies", default="all", help="comma-separated, or 'all'")
    sim.add_argument("--references", default="all", help="SRL, DRL or all")
    sim.add_argument("--degenerate", choices=["no_fix", "min_norm"],
                     help="collinear anchor sets: no fix (default) or paper-literal min-norm")
    sim.add_argument("--seed", type=int)
    sim.add_argument("--workers", type=int, default=min(2, os.cpu_count() or 1),
                     help="worker processes (default: up to 2)")
    sim.add_argument("--out", default="out/simulate", help="output directory")
    sim.add_argument("--no-figures", action="store_true", help="write the CSV files only")
    sim.set_defaults(func=_simulate)

    fly = sub.add_parser("fly", help="fly the survey, measure RSSI at each waypoint and "
                                     "localize live")
    fly.add_argument("mission", help="mission YAML file, e.g. missions/paper.yaml")
    fly.add_argument("--connect", default="udpin://0.0.0.0:14540",
                     help="MAVSDK connection URL (default suits PX4 SITL)")
    fly.add_argument("--sitl-stub", action="store_true",
                     help="start sitl_stub at the mission origin and fly it")
    fly.add_argument("--speedup", type=float, default=20.0,
                     help="simulated time factor of --sitl-stub (1 to 100)")
    fly.add_argument("--strategy", help="primary strategy (default: the mission's)")
    fly.add_argument("--reference", help="SRL or DRL (default: the mission's)")
    fly.add_argument("--radio", help="radio driver (default: the mission's)")
    fly.add_argument("--log", help="field log path (default out/flights/NAME-TIME.jsonl)")
    fly.add_argument("--control", choices=["mission", "guided", "observe"], default="mission",
                     help="mission: upload and start the survey; guided: goto each waypoint; "
                          "observe: never command, measure as the pilot flies")
    fly.set_defaults(func=_fly)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``companion`` console script; returns the exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.DEBUG if args.verbose else logging.WARNING,
                        format="%(levelname)s %(name)s: %(message)s")
    try:
        code: int = args.func(args)
    except CompanionError as e:
        print(f"{type(e).__name__}: {e}", file=sys.stderr)
        return e.exit_code
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    return code


if __name__ == "__main__":
    sys.exit(main())
