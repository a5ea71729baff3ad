"""Measurement latency of `companion fly` against sitl_stub: per waypoint, the wall time from
the arrival of the position a measurement is taken at to the measurement in the field log (the
figure issue 22 sets: p99 < 0.5 s at 20x on two loaded cores), and behind it the lag from the
measurement to every strategy x reference estimate of it in the log (the estimators run behind
the measurements and catch up). Flies the paper survey.

    python benchmarks/fly_latency.py [--speedup 20] [--stream-rates px4] [--load] [--smoke]

``--load`` runs ``stress-ng --cpu 2`` beside the flight (two CPU-bound workers on the two
cores: the rehearsal of a busy companion computer).
"""

from __future__ import annotations

import argparse
import asyncio
import shutil
import subprocess
import tempfile
from pathlib import Path

import numpy as np

from companion.config import load_mission
from companion.flight.options import FlightOptions
from companion.flight.runner import fly
from companion.flight.stub_process import StubProcess

LATENCY_GOAL_S = 0.5


def percentiles_ms(seconds: list[float]) -> str:
    """'median M ms, p99 P ms, max X ms' of wall-second figures."""
    ms = 1e3 * np.asarray(seconds)
    return (f"median {np.median(ms):.0f} ms, p99 {np.percentile(ms, 99):.0f} ms, "
            f"max {ms.max():.0f} ms")


async def main(speedup: float, stream_rates: str) -> None:
    mission = load_mission("missions/paper.yaml")
    o = mission.origin
    assert o.lat_deg is not None
    assert o.lon_deg is not None
    with tempfile.TemporaryDirectory() as tmp, \
            StubProcess(o.lat_deg, o.lon_deg, o.alt_m, speedup=speedup,
                        extra_args=("--stream-rates", stream_rates)) as stub:
        summary = await fly(mission, FlightOptions(url=stub.url, log_path=Path(tmp) / "f.jsonl",
                                                   strategy="CUM", reference="DRL"),
                            lambda _: None)
    p99_s = float(np.percentile(summary.latencies_s, 99))
    print(f"{summary.measurements} of {summary.waypoints} measured at {speedup:g}x "
          f"({stream_rates} streams), {summary.dropped_callbacks} MAVSDK callbacks dropped")
    print(f"  position -> measurement logged: {percentiles_ms(summary.latencies_s)} "
          f"({'meets' if p99_s < LATENCY_GOAL_S else 'MISSES'} the p99 < "
          f"{LATENCY_GOAL_S:g} s goal)")
    print(f"  measurement -> its estimates logged: {percentiles_ms(summary.estimate_lags_s)}")


if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("--speedup", type=float, default=20.0)
    ap.add_argument("--stream-rates", choices=["lite", "px4"], default="px4",
                    help="the stub's telemetry (default px4: PX4's own rates)")
    ap.add_argument("--load", action="store_true", help="stress-ng --cpu 2 beside the flight")
    ap.add_argument("--smoke", action="store_true",
                    help="the same flight at 50x (checks the script runs; latency at that speed "
                         "is not the figure to quote)")
    args = ap.parse_args()
    stress = None
    if args.load:
        if shutil.which("stress-ng") is None:
            raise SystemExit("--load needs stress-ng (apt-get install stress-ng)")
        stress = subprocess.Popen(["stress-ng", "--cpu", "2", "--quiet"])
    try:
        asyncio.run(main(50.0 if args.smoke else args.speedup, args.stream_rates))
    finally:
        if stress is not None:
            stress.terminate()
            stress.wait()
