"""Telemetry-to-logged-estimate latency of `companion fly`, per waypoint: the time from the
mission-progress message that signals an arrival to the moment all 16 strategy x reference
estimates are on disk (fsynced). Flies the paper survey against sitl_stub.

    python benchmarks/fly_latency.py [--speedup 20]
"""

from __future__ import annotations

import argparse
import asyncio
import tempfile
from pathlib import Path

import numpy as np

from companion.config import load_mission
from companion.flight.runner import FlightOptions, fly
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
    asyncio.run(main(ap.parse_args().speedup))
