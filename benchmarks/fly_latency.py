"""Telemetry-to-logged-estimate latency of `companion fly`, per waypoint: the time from the
mission-progress message that signals an arrival to the moment every strategy x reference
estimate (twelve strategies x SRL and DRL) is on disk (fsynced). Flies the paper survey against
sitl_stub.

    python benchmarks/fly_latency.py [--speedup 20] [--smoke]
"""

from __future__ import annotations

import argparse
import asyncio
import tempfile
from pathlib import Path

import numpy as np

from companion.config import load_mission
from companion.flight.options import FlightOptions
from companion.flight.runner import fly
from companion.flight.stub_process import StubProcess


async def main(speedup: float) -> None:
    mission = load_mission("missions/paper.yaml")
    o = mission.origin
    assert o.lat_deg is not None
    assert o.lon_deg is not None
    with tempfile.TemporaryDirectory() as tmp, \
            StubProcess(o.lat_deg, o.lon_deg, o.alt_m, speedup=speedup) as stub:
        summary = await fly(mission, FlightOptions(url=stub.url, log_path=Path(tmp) / "f.jsonl",
                                                   strategy="CUM", reference="DRL"),
                            lambda _: None)
    ms = 1e3 * np.array(summary.latencies_s)
    print(f"{len(ms)} measurements at speedup {speedup:g}: latency median {np.median(ms):.1f} ms, "
          f"p99 {np.percentile(ms, 99):.1f} ms, max {ms.max():.1f} ms")


if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("--speedup", type=float, default=20.0)
    ap.add_argument("--smoke", action="store_true",
                    help="the same flight at 50x (checks the script runs; latency at that speed "
                         "is not the figure to quote)")
    args = ap.parse_args()
    asyncio.run(main(50.0 if args.smoke else args.speedup))
