"""The paper survey flown by `companion fly` (mission control) against real PX4 v1.16 SITL
(SIH quadrotor, headless; ../shared/px4-sitl) at several speed factors, on an idle machine and
with `stress-ng --cpu 2` loading both cores, a fresh PX4 for every run. Per run: waypoints
measured of 121, missed, MAVSDK's dropped callbacks, the measurement latency (wall time from
the arrival of the position a measurement is taken at to the measurement in the field log:
median and p99), the estimators' lag behind it (p99), where the measurements were taken
(median height above home, and ENU up of the mission's origin: PX4's home is a few decimetres
off the altitude it was started at) and the wall time. Ends with the table docs/sitl_stub.md
publishes.

    python benchmarks/real_autopilot.py [--speeds 1,5,10] [--runs 3] [--loads idle,stress]
    python benchmarks/real_autopilot.py --smoke     # one short 10x flight (CI)

Without ../shared/px4-sitl (a plain clone) it says so in one line and exits 0.
"""

from __future__ import annotations

import argparse
import asyncio
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "tests" / "sitl"))

from px4_sitl import MISSING, Px4Sitl  # noqa: E402

from companion.config import Mission, load_mission, with_overrides  # noqa: E402
from companion.fieldlog import read_field_log  # noqa: E402
from companion.flight.options import FlightOptions  # noqa: E402
from companion.flight.runner import fly  # noqa: E402

LATENCY_GOAL_S = 0.5


@dataclass(frozen=True)
class Run:
    """One flight's figures (seconds are wall seconds, heights metres above home)."""

    speed: float
    load: str
    measured: int
    waypoints: int
    missed: int
    dropped: int
    latency_median_s: float
    latency_p99_s: float
    estimate_lag_p99_s: float
    cruise_alt_rel_m: float
    cruise_up_m: float
    wall_s: float
    error: str = ""

    def row(self) -> str:
        """A markdown table row."""
        if self.error:
            return f"| {self.speed:g}x | {self.load} | failed: {self.error} | | | | | | |"
        return (f"| {self.speed:g}x | {self.load} | {self.measured}/{self.waypoints} | "
                f"{self.missed} | {self.dropped} | {1e3 * self.latency_median_s:.0f} / "
                f"{1e3 * self.latency_p99_s:.0f} | {self.estimate_lag_p99_s:.2f} | "
                f"{self.cruise_alt_rel_m:.2f} / {self.cruise_up_m:.2f} | {self.wall_s:.0f} |")


HEADER = ("| PX4 speed | machine | measured | missed | dropped callbacks | latency median / p99 "
          "(ms) | estimate lag p99 (s) | measured at, median: above home / ENU up (m) | "
          "wall (s) |\n"
          "|---|---|---|---|---|---|---|---|---|")


async def fly_once(mission: Mission, speed: float, load: str, work: Path) -> Run:
    """A fresh PX4 at ``speed``, the survey flown, its figures."""
    log_path = work / f"flight-{speed:g}x-{load}-{time.monotonic_ns()}.jsonl"
    began = time.monotonic()
    with Px4Sitl(work / "px4", speed=speed) as px4:
        summary = await fly(mission, FlightOptions(
            url=px4.url, log_path=log_path, strategy=mission.localization.strategy,
            reference=mission.localization.reference, mission_timeout_s=3600.0),
            console=lambda _: None)
    log = read_field_log(log_path)
    above_home = [m.alt_rel_m for m in log.measurements]
    up = [m.up_m for m in log.measurements]
    return Run(speed=speed, load=load, measured=summary.measurements,
               waypoints=summary.waypoints, missed=summary.missed,
               dropped=summary.dropped_callbacks,
               latency_median_s=float(np.median(summary.latencies_s)),
               latency_p99_s=float(np.percentile(summary.latencies_s, 99)),
               estimate_lag_p99_s=float(np.percentile(summary.estimate_lags_s, 99)),
               cruise_alt_rel_m=float(np.median(above_home)), cruise_up_m=float(np.median(up)),
               wall_s=time.monotonic() - began)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--speeds", default="1,5,10", help="PX4 speed factors, comma-separated")
    ap.add_argument("--runs", type=int, default=3, help="flights per speed and load")
    ap.add_argument("--loads", default="idle,stress",
                    help="idle, stress (stress-ng --cpu 2 beside the flight), or both")
    ap.add_argument("--smoke", action="store_true",
                    help="one 10x flight of a 12-waypoint survey, idle (checks the script runs)")
    args = ap.parse_args()
    if MISSING:
        print(f"real_autopilot: skipped: {MISSING}")
        return
    mission = load_mission(REPO / "missions" / "paper.yaml")
    speeds = [float(s) for s in args.speeds.split(",")]
    loads = args.loads.split(",")
    runs = args.runs
    if args.smoke:
        mission = with_overrides(mission, {"survey.width_m": 90.0, "survey.height_m": 60.0,
                                           "radio.simulated_target_enu_m": (40.0, 25.0, 0.0)})
        speeds, loads, runs = [10.0], ["idle"], 1
    if "stress" in loads and shutil.which("stress-ng") is None:
        raise SystemExit("--loads stress needs stress-ng (apt-get install stress-ng)")
    results: list[Run] = []
    with tempfile.TemporaryDirectory() as tmp:
        for load in loads:
            for speed in speeds:
                for _ in range(runs):
                    stress = (subprocess.Popen(["stress-ng", "--cpu", "2", "--quiet"])
                              if load == "stress" else None)
                    try:
                        run = asyncio.run(fly_once(mission, speed, load, Path(tmp)))
                    except Exception as e:  # a failed flight is a row of the table too
                        run = Run(speed, load, 0, 0, 0, 0, np.nan, np.nan, np.nan, np.nan,
                                  np.nan, np.nan, error=f"{type(e).__name__}: {e}")
                    finally:
                        if stress is not None:
                            stress.terminate()
                            stress.wait()
                    results.append(run)
                    print(run.row(), flush=True)
    print()
    print(HEADER)
    for run in results:
        print(run.row())
    flown = [r for r in results if not r.error]
    worst = max((r.latency_p99_s for r in flown), default=np.nan)
    print(f"\n{sum(r.measured == r.waypoints for r in flown)} of {len(results)} runs measured "
          f"every waypoint; worst latency p99 {1e3 * worst:.0f} ms (goal < "
          f"{1e3 * LATENCY_GOAL_S:.0f} ms)")


if __name__ == "__main__":
    main()
