"""Every benchmark in its --smoke mode (seconds each), so that none can rot unnoticed: this
checks that each runs and prints its figures, not the figures' values. The ones that compute
run two at a time (two cores); the ones that fly a vehicle or time a page run alone after them,
as their waits are on wall time. Each one's output is printed whole, in order, with its
seconds, and the five slowest last.

    python3 .ci/smoke.py
"""

from __future__ import annotations

import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
ALONE = {"real_autopilot", "stub_flight", "fly_latency", "soak", "signing_relay", "view_latency"}
"""Benchmarks that fly a vehicle (the stub or real PX4) or time a browser: never beside another."""


def _run(bench: Path) -> tuple[Path, int, str, float]:
    t0 = time.monotonic()
    r = subprocess.run([sys.executable, str(bench), "--smoke"], cwd=REPO, capture_output=True,
                       text=True)
    return bench, r.returncode, r.stdout + r.stderr, time.monotonic() - t0


def main() -> int:
    benches = sorted([*REPO.glob("benchmarks/*.py"), *REPO.glob("benchmarks/studies/*.py")])
    computing = [b for b in benches if b.stem not in ALONE]
    with ThreadPoolExecutor(max_workers=2) as pool:
        results = list(pool.map(_run, computing))
    results += [_run(b) for b in benches if b.stem in ALONE]
    failed = []
    for bench, code, output, seconds in results:
        name = bench.relative_to(REPO)
        print(f"== python3 {name} --smoke ({seconds:.0f} s)")
        print(output, end="" if output.endswith("\n") or not output else "\n")
        if code != 0:
            failed.append(f"{name} (exit {code})")
    slowest = sorted(results, key=lambda r: -r[3])[:5]
    print("== the five slowest smoke runs: " + ", ".join(
        f"{b.relative_to(REPO)} {s:.0f} s" for b, _, _, s in slowest))
    if failed:
        print("smoke runs failed: " + ", ".join(failed))
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
