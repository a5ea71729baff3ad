"""Why ML-CH's sandwich covers too little early in the realistic flight (docs/realistic.md,
section 2): its coverage taken apart at the checkpoints of benchmarks/realistic.py. Prints
figures, not a test.

    python benchmarks/studies/early_coverage.py [--trials 40] [--isotropic] [--smoke]

missions/realistic.yaml, its 9 interior targets of the 5 x 5 grid (seed 1, the draws of
realistic.py), ML-CH's tracker and at each checkpoint the refit of realistic.py. The share of
trials whose true error lies inside the 95 % ellipse of:

* the sandwich (dc estimated, as flown), and by quarter of its predicted error;
* the sandwich with the world's dc (30 m) given;
* the sandwich with its Jacobian at the true position ((a, b) and the scale as fitted);
* the region grown where the cost is not quadratic (ml_channel.region, as ML-CH reports);

and the share of trials whose profile likelihood ratio at the true position, over the mean
eigenvalue of C V (the outside test's adjustment), is within chi^2_2's 95 % point: the
likelihood's own region, which no region grown from the estimate can exceed by much.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import numpy.typing as npt

from companion.config import load_mission, with_overrides
from companion.localization import History, Tracker, make_strategy
from companion.localization.anchor_arrays import kernel_array
from companion.localization.area import AreaBox
from companion.localization.circular_error import chi2_2_quantile, inside_ellipse
from companion.localization.ml_channel import ChannelFit, ChannelProblem, fit_channel, kernel
from companion.simulate import draw_ranges_m, experiments

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # goals.py, realistic.py
from goals import on_boundary
from realistic import CHECKPOINTS_M, MISSION, checkpoint_indices

FloatArray = npt.NDArray[np.float64]
WORLD_DC_M = 30.0
"""missions/realistic.yaml's radio.shadowing_decorrelation_m."""


class Problem(ChannelProblem):
    """A ChannelProblem that also gives the profile cost at given positions."""

    def cost_at(self, xy: FloatArray, scale_ln: FloatArray, rows: npt.NDArray[np.bool_]
                ) -> FloatArray:
        """The Huber cost (N,) at ``xy`` (N, 2), (a, b) profiled, at the scales ``scale_ln``
        (the outside test's ``kernel.profile_costs``), NaN where not ``rows``."""
        cost = np.full(len(rows), np.nan)
        kernel.profile_costs(self._anchors, self._log_range, self._weight, self.z_t,
                             self.count, kernel_array(xy), kernel_array(scale_ln),
                             np.require(rows, requirements=["C", "W"]), cost)
        return cost


def kernel_rows(fit: ChannelFit, xy: FloatArray) -> FloatArray:
    """The kernel's fit rows (N, 5) at positions ``xy`` (N, 2) with the fit's a, b and scale."""
    return kernel_array(np.column_stack([xy, fit.log_offset, fit.exponent_ratio,
                                         fit.scale_ln]))


def checkpoint(anchors: FloatArray, ranges: FloatArray, start: FloatArray, truth: FloatArray,
               area: AreaBox | None, span_m: float
               ) -> dict[str, npt.NDArray[np.bool_] | FloatArray]:
    """Every share's per-trial outcome at one checkpoint (trials with a fix)."""
    n = len(anchors)
    spans = np.full(n, span_m)

    def refit(decorrelation_m: float | None, region: bool) -> ChannelFit:
        return fit_channel(anchors, ranges, (start,), 0.0, area=area, covariance=True,
                           spans_m=spans, decorrelation_m=decorrelation_m, region=region)

    fit, given = refit(None, True), refit(WORLD_DC_M, False)
    sandwich = fit.sandwich_covariance_m2
    ok = fit.ok & given.ok
    problem = Problem.of(anchors, ranges, 0.0, spans_m=spans)
    at_truth, _, _ = problem.sandwich(kernel_rows(fit, np.broadcast_to(
        truth[:2], (len(ok), 2))), ok, None)
    _, info, _ = problem.sandwich(kernel_rows(fit, np.nan_to_num(fit.position_enu_m[:, :2])),
                                  ok, None)
    divisor = np.maximum(np.trace(info @ np.nan_to_num(sandwich), axis1=1,
                                  axis2=2) / 2.0, 1.0)
    cost = problem.cost_at(np.broadcast_to(truth[:2], (len(ok), 2)),
                           np.nan_to_num(fit.scale_ln, nan=1.0), ok)
    error = np.nan_to_num(fit.position_enu_m[:, :2] - truth[:2])[ok]
    given_error = np.nan_to_num(given.position_enu_m[:, :2] - truth[:2])[ok]
    return {"sandwich": inside_ellipse(error, sandwich[ok]),
            "dc given": inside_ellipse(given_error, given.sandwich_covariance_m2[ok]),
            "Jacobian at the truth": inside_ellipse(error, at_truth[ok, :2, :2]),
            "region grown": inside_ellipse(error, fit.covariance_m2[ok]),
            "likelihood's region": (2.0 * (cost - fit.cost) / divisor)[ok] <= chi2_2_quantile(),
            "predicted": np.sqrt(np.abs(np.trace(sandwich, axis1=1, axis2=2)))[ok]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=40)
    ap.add_argument("--isotropic", action="store_true",
                    help="the world with an isotropic receiving antenna instead of the dipole")
    ap.add_argument("--smoke", action="store_true",
                    help="3 trials, 30 m bins: checks that the script runs (figures mean nothing)")
    args = ap.parse_args()
    if args.smoke:
        print("smoke run: it checks that the script runs; its figures mean nothing")
    trials = 3 if args.smoke else args.trials
    mission = with_overrides(load_mission(MISSION), {
        "simulation.trials": trials, "simulation.grid": 5, "simulation.targets": "grid",
        "search.mode": "lawnmower", **({"localization.bin_m": 30} if args.smoke else {}),
        **({"radio.truth.antenna": "isotropic"} if args.isotropic else {})})
    spec = experiments(mission, ("ML",), ("DRL",))["grid"]
    checkpoints = checkpoint_indices(spec)
    anchors = spec.anchors_enu_m
    shares: dict[int, list[dict[str, npt.NDArray[np.bool_] | FloatArray]]] = {
        c: [] for c in checkpoints}
    for target in np.flatnonzero(~on_boundary(spec, mission)):
        ranges = draw_ranges_m(spec, int(target))[None]
        truth = spec.targets_enu_m[target]
        tracker = Tracker(make_strategy("ML-CH"), "DRL", spec.solver, (1, trials),
                          np.zeros((1, trials)))
        for n in range(1, max(checkpoints) + 2):
            step = tracker.update(History(anchors[:n], ranges[..., :n]))
            if n - 1 in checkpoints:
                shares[n - 1].append(checkpoint(anchors[:n], ranges[0, :, :n],
                                                step.estimate_enu_m[0], truth,
                                                spec.solver.area, spec.solver.anchor_span_m))
    print(f"== {MISSION}{', isotropic antenna' if args.isotropic else ''}: 9 interior targets x "
          f"{trials} trials; checkpoints at {', '.join(f'{d:g}' for d in CHECKPOINTS_M)} m and "
          "the last bin; 95 % coverage, averaged over targets ==")
    for c in checkpoints:
        per_target = shares[c]
        cells = [f"{name} {np.mean([np.mean(t[name]) for t in per_target]):.3f}"
                 for name in per_target[0] if name != "predicted"]
        predicted = np.concatenate([t["predicted"] for t in per_target]).astype(float)
        covered = np.concatenate([t["sandwich"] for t in per_target])
        edges = np.quantile(predicted, [0.25, 0.5, 0.75])
        quarter = np.searchsorted(edges, predicted)
        print(f"{spec.distance_m[c]:>6,.0f} m ({c + 1} bins): " + ", ".join(cells))
        print("    the sandwich by quarter of its predicted error (smallest first): " + ", ".join(
            f"{np.mean(covered[quarter == q]):.3f}" for q in range(4)))


if __name__ == "__main__":
    main()
