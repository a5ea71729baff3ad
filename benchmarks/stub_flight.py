#!/usr/bin/env python3
"""Wall time of the 121-waypoint survey flown by MAVSDK against ``sitl-stub`` at several
speedups, and the stub's CPU use.

Run:  python benchmarks/stub_flight.py [--speedups 10 50 100] [--autopilot px4]
          [--stream-rates lite|px4] [--smoke]

The stub runs as a child process (as a user would run it); its CPU time comes from
``getrusage(RUSAGE_CHILDREN)`` after it exits. The survey generator lives in tests/sitl until the
companion's planner replaces it.
"""

from __future__ import annotations

import argparse
import asyncio
import resource
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "tests" / "sitl"))

from mavsdk import LogLevel, log_subscribe  # noqa: E402
from mavsdk.asyncio.plugins.action import ActionAsync  # noqa: E402
from mavsdk.asyncio.plugins.mission import MissionAsync  # noqa: E402
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync  # noqa: E402
from sitl_helpers import (  # noqa: E402
    free_udp_port,
    lawnmower,
    mavsdk_autopilot,
    mission_plan,
    wait_healthy,
)

FLIGHT_TIMEOUT_S = 600.0


async def fly(port: int) -> tuple[float, float]:
    """Upload and fly the survey; return (upload wall s, flight wall s)."""
    async with mavsdk_autopilot(port) as system:
        mission = MissionAsync(system)
        await wait_healthy(TelemetryAsync(system))
        await mission.set_return_to_launch_after_mission(False)
        t0 = time.monotonic()
        await mission.upload_mission(mission_plan(lawnmower()))
        upload_s = time.monotonic() - t0
        t0 = time.monotonic()
        async with asyncio.timeout(FLIGHT_TIMEOUT_S):
            await ActionAsync(system).arm()
            await mission.start_mission()
            async for progress in mission.subscribe_mission_progress():
                if progress.total and progress.current == progress.total:
                    break
        return upload_s, time.monotonic() - t0


def run_one(speedup: float, autopilot: str, stream_rates: str) -> dict[str, float]:
    port = free_udp_port()
    cpu0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    proc = subprocess.Popen(
        [sys.executable, "-m", "sitl_stub", "--autopilot", autopilot, "--connect",
         f"udpout:127.0.0.1:{port}", "--speedup", f"{speedup:g}", "--stream-rates", stream_rates,
         "--log-level", "WARNING"],
        cwd=REPO,
    )  # fmt: skip
    t0 = time.monotonic()
    try:
        upload_s, flight_s = asyncio.run(fly(port))
    finally:
        proc.send_signal(2)
        proc.wait(timeout=10)
    alive_s = time.monotonic() - t0
    cpu1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu_s = (cpu1.ru_utime - cpu0.ru_utime) + (cpu1.ru_stime - cpu0.ru_stime)
    return {"upload_s": upload_s, "flight_s": flight_s, "cpu_s": cpu_s, "alive_s": alive_s}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--speedups", type=float, nargs="+", default=[10.0, 50.0, 100.0])
    parser.add_argument("--autopilot", choices=["px4", "ardupilot"], default="px4")
    parser.add_argument("--stream-rates", choices=["lite", "px4"], default="lite",
                        help="the stub's telemetry (px4: PX4's rates, ~100 messages per "
                             "simulated s, uncapped)")
    parser.add_argument("--smoke", action="store_true",
                        help="one flight at 100x (checks the script runs)")
    args = parser.parse_args()
    if args.smoke:
        args.speedups = [100.0]
    log_subscribe(lambda level, *_: level < LogLevel.WARN)
    print(f"121-waypoint survey (3.6 km at 10 m/s), {args.autopilot} stub with "
          f"{args.stream_rates} stream rates, MAVSDK client")
    print(f"{'speedup':>8} {'upload s':>9} {'flight s':>9} {'stub CPU s':>11} {'stub CPU %':>11}")
    for speedup in args.speedups:
        r = run_one(speedup, args.autopilot, args.stream_rates)
        cpu_pct = 100.0 * r["cpu_s"] / r["alive_s"]
        print(f"{speedup:8g} {r['upload_s']:9.2f} {r['flight_s']:9.1f} {r['cpu_s']:11.2f} "
              f"{cpu_pct:10.0f}%", flush=True)  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
