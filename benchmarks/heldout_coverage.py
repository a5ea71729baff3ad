"""Is the 95 % region that ``companion analyze FLIGHT.csv`` states calibrated and sharp on logs
it was not tuned on, and does it say ``outside`` when the emitter is? Prints figures, not a test.

    python benchmarks/heldout_coverage.py [--worlds 40] [--first-seed 7001] [--workers 2]
                                          [--smoke]

The worlds come from benchmarks/heldout_worlds.py (a generator independent of
``companion.world``; seeds from 7001 on, which no default was tuned on), half with the emitter
inside the survey, half 50-200 m outside. Each CSV goes through the path ``companion analyze``
takes with no mission (import, ground rows dropped, 10 m bins, the channel fitted, ML-CH
replayed; only ML-CH, the primary, is run), and the primary's 95 % region is read at 50, 60,
..., 100 % of the bins. Printed, with the issue-23 goal beside each figure:

- inside worlds: the share with a bounded region, coverage (truth within the radius) at the end
  and pooled over the checkpoints from mid-flight on (goal 0.90-0.98; a region that is not
  bounded counts as not covering), the median radius over the median error (goal <= 3; an
  ideal Gaussian gives 2.1), the largest radius (goal <= 1 km), and false ``outside`` calls at
  the end (goal <= 5 %);
- outside worlds: the share called ``outside`` at the end (goal >= 90 %) and of those, the
  share whose compass point is within 45 degrees of the truth's.
"""

from __future__ import annotations

import argparse
import math
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pymap3d
from heldout_worlds import World, draw_world, write_world_csv  # benchmarks/, the script's own

from companion.analysis.importers import import_log
from companion.analysis.replay import replay_log
from companion.errors import FieldLogError

CHECKPOINTS = (0.5, 0.6, 0.7, 0.8, 0.9, 1.0)
COMPASS = ("N", "NE", "E", "SE", "S", "SW", "W", "NW")


@dataclass(frozen=True)
class Checkpoint:
    """The primary at one checkpoint: horizontal error and radius (metres; NaN: none), the
    region's call and its compass point."""

    error_m: float
    radius_m: float
    region: str
    towards: str | None


def evaluate(world: World) -> list[Checkpoint]:
    """Write the world's CSV, replay it as analyze does, read the primary at the checkpoints
    (a log analyze refuses reads ``refused`` at each)."""
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / f"world{world.seed}.csv"
        write_world_csv(world, path)
        try:
            replay = replay_log(import_log(path, None, None), strategies=("ML-CH",))
        except FieldLogError:
            return [Checkpoint(math.nan, math.nan, "refused", None) for _ in CHECKPOINTS]
    origin = replay.origin
    lat, lon = world.emitter_wgs84
    truth = np.array(pymap3d.geodetic2enu(lat, lon, origin.alt_m, origin.lat_deg,
                                          origin.lon_deg, origin.alt_m)[:2])
    track = replay.primary
    n = len(track.radius95_m)
    out = []
    for f in CHECKPOINTS:
        i = max(math.ceil(f * n) - 1, 0)
        call = track.regions[i]
        error = float(np.hypot(*(track.estimate_enu_m[i, :2] - truth)))
        out.append(Checkpoint(error, float(track.radius95_m[i]), call.region, call.towards))
    return out


def _near(towards: str | None, truth: str) -> bool:
    """Whether a called compass point (or one of ``W and E``) is within 45 degrees of truth's."""
    if towards is None:
        return False
    k = COMPASS.index(truth)
    return any(p in COMPASS and min((COMPASS.index(p) - k) % 8, (k - COMPASS.index(p)) % 8) <= 1
               for p in towards.split(" and "))


def _goal(ok: bool) -> str:
    return "meets" if ok else "MISSES"


def report(worlds: list[World], results: list[list[Checkpoint]]) -> None:
    """The table of the module docstring."""
    pairs = list(zip(worlds, results, strict=True))
    inside = [r for w, r in pairs if w.inside]
    outside = [(w, r[-1]) for w, r in pairs if not w.inside]
    if inside:
        _report_inside(inside)
    if outside:
        _report_outside(outside)


def _covers(c: Checkpoint) -> bool:
    return c.region in ("bounded", "outside") and c.error_m <= c.radius_m


def _report_inside(inside: list[list[Checkpoint]]) -> None:
    end = [r[-1] for r in inside]
    covered = float(np.mean([_covers(c) for c in end]))
    covered_mid = float(np.mean([_covers(c) for r in inside for c in r]))
    radii = np.array([c.radius_m for c in end if np.isfinite(c.radius_m)])
    errors = np.array([c.error_m for c in end])
    ratio = float(np.median(radii) / np.median(errors)) if len(radii) else math.nan
    false_out = float(np.mean([c.region == "outside" for c in end]))
    bounded = float(np.mean([c.region == "bounded" for c in end]))
    print(f"inside worlds: {len(inside)}")
    print(f"  bounded at the end             {bounded:6.2f}")
    print(f"  coverage at the end            {covered:6.2f}   goal 0.90-0.98: "
          f"{_goal(0.90 <= covered <= 0.98)}")
    print(f"  coverage from mid-flight on    {covered_mid:6.2f}   goal 0.90-0.98: "
          f"{_goal(0.90 <= covered_mid <= 0.98)}")
    for k, f in enumerate(CHECKPOINTS):
        at = [r[k] for r in inside]
        held = [c for c in at if np.isfinite(c.radius_m)]
        print(f"    at {f:4.0%} of the bins: {len(held)} of {len(at)} with a radius, "
              f"{sum(c.error_m <= c.radius_m for c in held)} of them holding the truth; "
              + ", ".join(f"{name} {sum(c.region == name for c in at)}"
                          for name in ("outside", "unbounded", "implausible", "refused")
                          if any(c.region == name for c in at)))
    print(f"  median error / radius (m)      {np.median(errors):6.1f} / "
          f"{np.median(radii) if len(radii) else math.nan:.1f}")
    print(f"  median radius / median error   {ratio:6.2f}   goal <= 3: {_goal(ratio <= 3)}")
    largest = float(radii.max()) if len(radii) else math.nan
    print(f"  largest radius (m)             {largest:6.0f}   goal <= 1000: "
          f"{_goal(not largest > 1000)}")
    print(f"  called outside (false)         {false_out:6.2f}   goal <= 0.05: "
          f"{_goal(false_out <= 0.05)}")


def _report_outside(outside: list[tuple[World, Checkpoint]]) -> None:
    share = float(np.mean([c.region == "outside" for _, c in outside]))
    right = [_near(c.towards, w.compass()) for w, c in outside if c.region == "outside"]
    print(f"outside worlds: {len(outside)} (50-200 m beyond the edge)")
    print(f"  called outside at the end      {share:6.2f}   goal >= 0.90: "
          f"{_goal(share >= 0.90)}")
    print(f"  of those, direction right      {np.mean(right) if right else math.nan:6.2f}")
    calls: dict[str, int] = {}
    for _, c in outside:
        calls[c.region] = calls.get(c.region, 0) + 1
    print("  calls: " + ", ".join(f"{k} {v}" for k, v in sorted(calls.items())))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--worlds", type=int, default=40, help="half inside, half outside")
    p.add_argument("--first-seed", type=int, default=7001)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--smoke", action="store_true", help="two worlds, to check it runs")
    p.add_argument("--verbose", action="store_true", help="a line per world")
    args = p.parse_args()
    count = 2 if args.smoke else args.worlds
    worlds = [draw_world(args.first_seed + k, inside=k % 2 == 0) for k in range(count)]
    started = time.perf_counter()
    with ProcessPoolExecutor(max_workers=args.workers) as pool:
        results = list(pool.map(evaluate, worlds))
    print(f"{count} held-out worlds (seeds {args.first_seed}-{args.first_seed + count - 1}), "
          f"{time.perf_counter() - started:.0f} s")
    if args.verbose:
        for w, r in zip(worlds, results, strict=True):
            c = r[-1]
            print(f"  seed {w.seed} {'inside ' if w.inside else 'outside'} n {w.exponent:.1f} "
                  f"sigma {w.sigma_db:.1f} dc {w.decorrelation_m:.0f} beyond "
                  f"{w.beyond_edge_m():.0f} m ({w.compass()}): err {c.error_m:7.1f} r95 "
                  f"{c.radius_m:7.1f} {c.region} {c.towards or ''}")
    report(worlds, results)


if __name__ == "__main__":
    main()
