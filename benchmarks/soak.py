#!/usr/bin/env python3
"""Soak: consecutive ``companion fly`` flights in one process against fresh ``sitl-stub``
vehicles; the process's memory, open file descriptors and threads after each, and whether
every field log is complete.

Run:  python benchmarks/soak.py [--flights 20] [--speedup 20] [--mission missions/paper.yaml]
      python benchmarks/soak.py --smoke        # 2 flights at 50x (checks the script runs)

One event loop flies them all, as a long-running companion would. After each flight the
garbage collector runs and the figures are read from /proc/self: VmRSS (MiB), the entries of
/proc/self/fd and of /proc/self/task. Growth is the least-squares slope over the flights after
the first two (the first compiles or loads the estimators and MAVSDK's server); "flat" means
under 1 MiB per flight and no descriptor or thread left behind. A log is complete when it has
no damaged line, every waypoint's measurement and a ``survey_complete`` event.
"""

from __future__ import annotations

import argparse
import asyncio
import gc
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from companion.config import load_mission
from companion.fieldlog import read_field_log
from companion.flight.options import FlightOptions
from companion.flight.runner import fly
from companion.flight.stub_process import StubProcess

REPO = Path(__file__).resolve().parents[1]
WARM_FLIGHTS = 2
"""Flights left out of the growth slope (compiling, MAVSDK's first server start)."""
FLAT_RSS_MIB_PER_FLIGHT = 1.0


def rss_mib() -> float:
    """This process's resident set (MiB), from /proc/self/status."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    raise RuntimeError("no VmRSS in /proc/self/status")


def count(folder: str) -> int:
    return len(os.listdir(folder))


async def soak(mission_path: Path, flights: int, speedup: float, out: Path) -> list[dict]:
    mission = load_mission(mission_path)
    o = mission.origin
    home = (o.lat_deg if o.lat_deg is not None else 35.7275,
            o.lon_deg if o.lon_deg is not None else -78.696, o.alt_m)
    rows = []
    for k in range(flights):
        log_path = out / f"flight-{k:02d}.jsonl"
        t0 = time.monotonic()
        with StubProcess(*home, speedup=speedup) as stub:
            options = FlightOptions(url=stub.url, log_path=log_path,
                                    strategy=mission.localization.strategy,
                                    reference=mission.localization.reference,
                                    time_scale=speedup)
            summary = await fly(mission, options, console=lambda _line: None)
        wall_s = time.monotonic() - t0
        gc.collect()
        log = read_field_log(log_path)
        complete = (log.damaged_lines == 0
                    and len(log.measurements) == summary.waypoints
                    and any(e.name == "survey_complete" for e in log.events))
        rows.append({"flight": k + 1, "wall_s": wall_s, "rss_mib": rss_mib(),
                     "fds": count("/proc/self/fd"), "threads": count("/proc/self/task"),
                     "measured": len(log.measurements), "planned": summary.waypoints,
                     "complete": complete})
        r = rows[-1]
        print(f"{r['flight']:6d} {r['wall_s']:7.1f} {r['rss_mib']:9.1f} {r['fds']:5d} "
              f"{r['threads']:8d} {r['measured']:4d}/{r['planned']:<4d} "
              f"{'yes' if complete else 'NO'}", flush=True)
    return rows


def report(rows: list[dict]) -> bool:
    """Print the growth figures; True when memory, fds and threads are flat and every log
    complete."""
    steady = rows[WARM_FLIGHTS:] if len(rows) > WARM_FLIGHTS + 1 else rows
    x = np.array([r["flight"] for r in steady], dtype=float)
    rss = np.array([r["rss_mib"] for r in steady])
    slope = float(np.polyfit(x, rss, 1)[0]) if len(steady) > 1 else 0.0
    fds = steady[-1]["fds"] - steady[0]["fds"]
    threads = steady[-1]["threads"] - steady[0]["threads"]
    complete = sum(r["complete"] for r in rows)
    print(f"\nRSS {steady[0]['rss_mib']:.1f} -> {steady[-1]['rss_mib']:.1f} MiB over flights "
          f"{steady[0]['flight']}-{steady[-1]['flight']}: {slope:+.2f} MiB per flight")
    print(f"open fds {steady[0]['fds']} -> {steady[-1]['fds']} ({fds:+d}), threads "
          f"{steady[0]['threads']} -> {steady[-1]['threads']} ({threads:+d})")
    print(f"complete logs: {complete} of {len(rows)}")
    flat = abs(slope) < FLAT_RSS_MIB_PER_FLIGHT and fds <= 0 and threads <= 0
    print(f"verdict: {'flat' if flat else 'GROWING'}, "
          f"{'every log complete' if complete == len(rows) else 'INCOMPLETE LOGS'}")
    return flat and complete == len(rows)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--flights", type=int, default=20)
    parser.add_argument("--speedup", type=float, default=20.0)
    parser.add_argument("--mission", type=Path, default=REPO / "missions" / "paper.yaml")
    parser.add_argument("--smoke", action="store_true",
                        help="2 flights at 50x (checks the script runs)")
    args = parser.parse_args()
    if args.smoke:
        args.flights, args.speedup = 2, 50.0
    print(f"{args.flights} flights of {args.mission.name} at {args.speedup:g}x in one process")
    print(f"{'flight':>6} {'wall s':>7} {'RSS MiB':>9} {'fds':>5} {'threads':>8} "
          f"{'measured':>9} complete")
    with tempfile.TemporaryDirectory(prefix="soak-") as out:
        rows = asyncio.run(soak(args.mission, args.flights, args.speedup, Path(out)))
    ok = report(rows)
    return 0 if ok or args.smoke else 1


if __name__ == "__main__":
    sys.exit(main())
