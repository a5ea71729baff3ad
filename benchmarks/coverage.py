"""Does the stated 95 % radius hold the emitter in 95 % of flights? Prints figures, not a test.

    python benchmarks/coverage.py [--trials 100] [--grid 5] [--seed 1]
                                  [--missions missions/paper.yaml,missions/field.yaml]
                                  [--strategies PRIMARY|LIST] [--every-anchor]
                                  [--prior-targets K] [--smoke]

Per mission (default the paper's and the field's), over its target grid (``--grid`` per side,
the survey's corners and edges included) x ``--trials`` worlds drawn as ``companion simulate``
draws them (:func:`companion.simulate.monte_carlo.draw_ranges_m`), the Monte Carlo's batched
tracker of each strategy (default the mission's primary ``localization.strategy`` /
``reference``) flies the survey; at the anchor closing each tenth of the flight distance after
the first radius (the anchor at which the anchors leave a line: no radius is stated before,
:mod:`companion.localization.uncertainty`), the estimate's 95 % radius comes from the code the
flight's localizer uses (:func:`companion.localization.uncertainty.predicted_error`, the
posterior) and the table gives, over the trials with a radius, the fraction whose true (east,
north) error lies inside it (goal 0.93-0.97), the median radius and RMS error, and, for
comparison, the same fraction for the circle holding 95 % of the CRLB's normal at the fix (the
floor read as an error bar: what the flight showed before). ``min`` is the smallest coverage
over every anchor from the first radius (``--every-anchor``; slower); the trials with an
estimate but no radius before it are counted apart. ``--prior-targets K`` flies K targets
drawn uniformly from the posterior's prior (the survey grown by ``PRIOR_MARGIN``) instead of
the grid: there the coverage is 0.95 at every anchor if the posterior is computed right,
whatever the geometry (the grid, with most targets on the survey's edge, is the harder test).
"""

from __future__ import annotations

import argparse
import dataclasses
import time
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from companion.config import load_mission
from companion.localization import History, Reference, Tracker, make_strategy
from companion.localization.bounds import horizontal_covariance_m2
from companion.localization.circular_error import circle_radius_m
from companion.localization.strategies import line_spread_m
from companion.localization.uncertainty import PRIOR_MARGIN, error_model, predicted_error
from companion.simulate.job import experiments
from companion.simulate.monte_carlo import SimulationSpec, draw_ranges_m, target_chunks

FloatArray = npt.NDArray[np.float64]
MISSIONS = "missions/paper.yaml,missions/field.yaml"
TENTHS = 10
GOAL = (0.93, 0.97)
"""The coverage the stated 95 % radius should reach at every anchor (issue 16)."""


def first_radius(anchors_enu_m: FloatArray, min_spread_m: float) -> int:
    """The first anchor (0-based) at which the anchors so far leave a line (spread
    ``min_spread_m`` about their best-fit line): the first that can have a radius (the last
    anchor if none does)."""
    return next((n - 1 for n in range(2, len(anchors_enu_m) + 1)
                 if line_spread_m(anchors_enu_m[:n, :2]) >= min_spread_m),
                len(anchors_enu_m) - 1)


def checkpoints(distance_m: FloatArray, first: int) -> list[int]:
    """The anchor index (0-based) closing each tenth of the flight distance from anchor
    ``first`` (the first radius) to the last."""
    start, end = distance_m[first], distance_m[-1]
    return [int(np.searchsorted(distance_m, start + (end - start) * k / TENTHS))
            for k in range(1, TENTHS + 1)]


def prior_targets(spec: SimulationSpec, count: int, seed: int) -> SimulationSpec:
    """``spec`` with ``count`` targets drawn uniformly from the prior's rectangle (the survey
    area grown by PRIOR_MARGIN of its shorter side) at the targets' altitude, ENU metres."""
    area = spec.solver.area
    if area is None:
        raise SystemExit("--prior-targets: the mission has no area prior "
                         "(localization.area_constraint: false)")
    grow = PRIOR_MARGIN * min(area.width_m, area.height_m)
    rng = np.random.default_rng(seed)
    u = rng.uniform(-grow, area.width_m + grow, count)
    v = rng.uniform(-grow, area.height_m + grow, count)
    ae, an = area.along
    east = area.corner_enu_m[0] + u * ae - v * an
    north = area.corner_enu_m[1] + u * an + v * ae
    up = np.full(count, spec.targets_enu_m[0, 2])
    return dataclasses.replace(spec, targets_enu_m=np.column_stack([east, north, up]))


def run(spec: SimulationSpec, strategy: str, reference: Reference,
        every_anchor: bool) -> dict[str, npt.NDArray[Any]]:
    """Per anchor (N,): trials inside the posterior radius and the CRLB circle, trials with a
    radius, sums of squared error over them, and the trials with an estimate but no radius
    from the third anchor to the first radius; anchors without a tally are 0."""
    model = error_model(spec.channel.exponent, spec.channel.shadowing_sigma_db,
                        make_strategy(strategy))
    anchors = spec.anchors_enu_m
    n_anchor = len(anchors)
    first = first_radius(anchors, spec.solver.min_anchor_spread_m)
    marks = set(checkpoints(spec.distance_m, first)) | (set(range(first, n_anchor))
                                                        if every_anchor else set())
    out = {k: np.zeros(n_anchor) for k in ("inside", "inside_crlb", "count", "unstated",
                                           "sq_error")}
    radii: dict[int, list[FloatArray]] = {n: [] for n in marks}
    for targets in target_chunks(len(spec.targets_enu_m)):
        ranges = np.stack([draw_ranges_m(spec, t) for t in targets])  # (t, trials, N)
        truth = spec.targets_enu_m[targets][:, None, :]
        tracker = Tracker(make_strategy(strategy), reference, spec.solver, ranges.shape[:2],
                          spec.targets_enu_m[targets][:, None, 2])
        for n in range(1, n_anchor + 1):
            history = History(anchors[:n], ranges[..., :n])
            step = tracker.update(history)
            estimate = step.estimate_enu_m
            if 3 <= n <= first and every_anchor:
                out["unstated"][n - 1] += np.isfinite(estimate).all(axis=-1).sum()
            if n - 1 not in marks:
                continue
            pred = predicted_error(history, estimate, spec.solver, model)
            has = np.isfinite(estimate).all(axis=-1) & np.isfinite(pred.radius95_m)
            error = np.linalg.norm((estimate - truth)[..., :2], axis=-1)
            crlb_cov = horizontal_covariance_m2(anchors[:n], np.nan_to_num(estimate),
                                                model.exponent, model.sigma_db)
            crlb_r = circle_radius_m(crlb_cov)
            i = n - 1
            out["count"][i] += has.sum()
            out["inside"][i] += (has & (error <= pred.radius95_m)).sum()
            out["inside_crlb"][i] += (has & (error <= crlb_r)).sum()
            out["sq_error"][i] += np.where(has, error, 0.0).__pow__(2).sum()
            radii[i].append(pred.radius95_m[has])
    stated = {i: np.concatenate(r) for i, r in radii.items()}
    out["median_radius"] = np.array([np.median(stated[i]) if len(stated.get(i, ())) else np.nan
                                     for i in range(n_anchor)])
    out["marks"] = np.array(sorted(marks))
    out["tenths"] = np.array(checkpoints(spec.distance_m, first))
    return out


def report(label: str, spec: SimulationSpec, tally: dict[str, npt.NDArray[Any]],
           every_anchor: bool) -> None:
    """Print one mission x strategy's table."""
    count = np.maximum(tally["count"], 1)
    print(f"\n{label}: {len(spec.targets_enu_m)} targets x {spec.trials} trials, "
          f"{len(spec.anchors_enu_m)} anchors")
    print("  flight   dist_m  anchor  coverage  crlb_coverage  median_r95_m  rmse_m")
    for k, i in enumerate(tally["tenths"]):
        rmse = np.sqrt(tally["sq_error"][i] / count[i])
        print(f"  {10 * (k + 1):4d} %  {spec.distance_m[i]:7.0f}  {i + 1:6d}  "
              f"{tally['inside'][i] / count[i]:8.3f}  {tally['inside_crlb'][i] / count[i]:13.3f}"
              f"  {tally['median_radius'][i]:12.2f}  {rmse:6.2f}")
    if every_anchor:
        marks = tally["marks"][tally["count"][tally["marks"]] > 0]
        cov = tally["inside"][marks] / count[marks]
        worst = int(marks[np.argmin(cov)])
        print(f"  every anchor from the first radius (anchor {marks[0] + 1}): coverage min "
              f"{cov.min():.3f} (anchor {worst + 1}), max {cov.max():.3f}, mean "
              f"{cov.mean():.3f}; {len(tally['marks']) - len(marks)} anchors without a radius")
        low, high = (" ".join(str(int(i) + 1) for i in marks[out]) or "none"
                     for out in (cov < GOAL[0], cov > GOAL[1]))
        print(f"  below {GOAL[0]}: anchors {low}; above {GOAL[1]}: anchors {high}")
        print(f"  before it (anchors 3-{marks[0]}): {int(tally['unstated'].sum())} estimates "
              f"(trials x anchors) without a radius")


def main() -> None:
    """Parse the arguments, run every mission x strategy and print the tables."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=100)
    parser.add_argument("--grid", type=int, default=5)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--missions", default=MISSIONS)
    parser.add_argument("--strategies", default="",
                        help="comma-separated; default each mission's primary")
    parser.add_argument("--every-anchor", action="store_true")
    parser.add_argument("--prior-targets", type=int, default=0,
                        help="K targets drawn from the prior instead of the grid")
    parser.add_argument("--smoke", action="store_true", help="3 x 3 targets x 8 trials")
    args = parser.parse_args()
    if args.smoke:
        args.trials, args.grid = 8, 3
    root = Path(__file__).resolve().parent.parent
    for path in args.missions.split(","):
        mission_path = str(root / path) if not Path(path).is_absolute() else path
        mission = load_mission(mission_path)
        mission = mission.model_copy(update={"simulation": mission.simulation.model_copy(
            update={"trials": args.trials, "grid": args.grid, "targets": "grid",
                    "seed": args.seed})})
        loc = mission.localization
        names = tuple(args.strategies.split(",")) if args.strategies else (loc.strategy,)
        for name in names:
            spec = experiments(mission, (name,), (loc.reference,))["grid"]
            if args.prior_targets:
                spec = prior_targets(spec, args.prior_targets, args.seed)
            began = time.perf_counter()
            tally = run(spec, name, loc.reference, args.every_anchor)
            drawn = " (targets from the prior)" if args.prior_targets else ""
            report(f"{mission.name} {name}/{loc.reference}{drawn}", spec, tally,
                   args.every_anchor)
            print(f"  ({time.perf_counter() - began:.0f} s)")


if __name__ == "__main__":
    main()
