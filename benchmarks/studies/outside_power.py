"""Why ML-CH's outside test has little power in the correlated world of
benchmarks/studies/channel_unknown.py (docs/localization.md, "Outside the survey"). Prints
figures, not a test.

    python benchmarks/studies/outside_power.py [--trials 500] [--null-trials 2000] [--seed 1]
        [--smoke]

The world is channel_unknown.py's: the paper's survey at 20 m, n = 4 where alpha = 2 is
assumed, 7 dB of shadowing correlated over 30 m; emitters 30-300 m south of the survey's
centre, and "null" emitters on the area's boundary (the south edge's middle, the south-west
and north-east corners), where a call is false. Anchors at the 121 waypoints or 361 bins.

1. The information: the noise-free non-centrality lambda, the least misfit of an emitter in
   the area (any exponent ratio b >= 0.1, PL0 free) to the readings of one D m south, in
   shadowing variances, the readings independent and with the true correlation whitened. A
   1 % one-sided test reaches about Phi(sqrt(lambda) - 2.33).
2. An oracle: the Gaussian profile likelihood ratio at the true sigma, (a, b >= 0.1) profiled
   and the position searched on a grid to 3 km, independent or whitened with the true
   correlation (bins as points at their centres); its 1 % threshold from the null emitters
   (2 x ``--null-trials`` each: the edge's middle, the worse corner) and its power.
3. ML-CH's test from the inside (waypoints, dc given and fitted): where the unconstrained refit
   of an edge fit goes (the share that runs away, b >= 5 or ln d flat, and is not tested; the
   median north of the others), the divisor at the refit and at the constrained fit; its
   called and false-call rates, and those of the test with the two changes that raise its
   power (the divisor taken at the constrained fit, the dc from the refit's residuals; the
   refits that ran away tested too).
"""

from __future__ import annotations

import argparse
import math
from typing import Any

import numpy as np
import numpy.typing as npt
from channel_unknown import DECORRELATION_M, SIGMA_DB, SURVEY, readings
from scipy.stats import norm

from companion.localization.anchor_arrays import kernel_array
from companion.localization.area import AreaBox
from companion.localization.fix import NoFix
from companion.localization.ml_channel import (
    EDGE_TOLERANCE_M,
    MIN_EXPONENT_RATIO,
    OUTSIDE_THRESHOLD,
    ChannelProblem,
    _box,
    _identified,
    kernel,
)
from companion.localization.ml_channel.sandwich import sandwich_rows
from companion.mission import area_corners_enu_m

FloatArray = npt.NDArray[np.float64]

SOUTH_M = (30.0, 60.0, 100.0, 150.0, 200.0, 300.0)
NULLS = ((150.0, 0.0), (0.0, 0.0), (300.0, 300.0))
"""Emitters on the boundary (inside): the south edge's middle, the SW and NE corners."""
SHADOW_LN = SIGMA_DB * math.log(10.0) / 20.0
"""The shadowing in ln-range units at alpha = 2."""
AREA = AreaBox.from_corners(area_corners_enu_m(SURVEY))


def whitener(anchors: FloatArray) -> FloatArray:
    """L^-1 (S, S) with L L^T the shadowing's correlation exp(-|p_i - p_j| / dc)."""
    gaps = np.linalg.norm(anchors[:, None] - anchors[None], axis=-1)
    return np.linalg.inv(np.linalg.cholesky(np.exp(-gaps / DECORRELATION_M)))


def profile_misfit(anchors: FloatArray, grid: FloatArray, y: FloatArray, w: FloatArray
                   ) -> FloatArray:
    """min over a and b >= 0.1 of |W (y - a - b ln d(p))|^2 at every grid point (G, 2) for the
    ln ranges y (T, S): (G, T)."""
    d2 = (np.sum((anchors[None, :, :2] - grid[:, None]) ** 2, axis=-1) + anchors[None, :, 2] ** 2)
    ones = w @ np.ones(len(anchors))
    q1 = ones / np.linalg.norm(ones)
    x2 = (0.5 * np.log(d2)) @ w.T
    x2 -= (x2 @ q1)[:, None] * q1[None]
    size = np.linalg.norm(x2, axis=1)
    wy = y @ w.T
    wy -= (wy @ q1)[:, None] * q1[None]
    projection = x2 @ wy.T
    slope = projection / size[:, None] ** 2
    total = np.sum(wy**2, axis=1)[None]
    bounded = np.maximum(slope, MIN_EXPONENT_RATIO)
    return np.where(slope >= MIN_EXPONENT_RATIO, total - projection**2 / size[:, None] ** 2,
                    total - 2.0 * bounded * projection + bounded**2 * size[:, None] ** 2)


def information(binned: bool) -> None:
    """Section 1: the noise-free non-centrality south of the survey."""
    anchors = readings(np.array([150.0, -100.0, 0.0]), 1, (0,), decorrelation_m=0.0,
                       binned=binned)[0]
    steps = np.arange(0.0, 301.0, 5.0)
    inside = np.array([[e, n] for e in steps for n in steps])
    w = whitener(anchors)
    cells = []
    for south in (*SOUTH_M, 500.0):
        d = np.linalg.norm(anchors - [150.0, -south, 0.0], axis=1)
        y = (2.0 * np.log(d))[None]  # b = n / alpha = 2, a = 0: noise-free
        iid, white = (float(profile_misfit(anchors, inside, y, m).min()) / SHADOW_LN**2
                      for m in (np.eye(len(anchors)), w))
        cells.append(f"{south:.0f} m {iid:5.2f} / {white:4.2f} "
                     f"(~{norm.sf(2.326 - math.sqrt(white)):.2f})")
    print(f"  {len(anchors)} {'bins' if binned else 'waypoints'}: lambda i.i.d. / whitened "
          "(a 1 % test's power): " + ", ".join(cells))


def oracle(binned: bool, trials: int, null_trials: int, seed: int) -> None:
    """Section 2: the oracle likelihood ratio's thresholds and power."""
    axis = np.concatenate([-np.geomspace(3000.0, 210.0, 20), np.arange(-200.0, 501.0, 10.0),
                           np.geomspace(510.0, 3300.0, 20)])
    grid = np.array([[e, n] for e in axis for n in axis])
    inside = AREA.contains(grid, 0.0)

    def ratios(emitter: tuple[float, float], count: int, key: tuple[int, ...]
               ) -> dict[str, npt.NDArray[Any]]:
        anchors, ranges, _ = readings(np.array([*emitter, 0.0]), count, key,
                                      decorrelation_m=DECORRELATION_M, binned=binned)
        out = {}
        for name, w in (("i.i.d.", np.eye(len(anchors))), ("whitened", whitener(anchors))):
            parts = []
            for k in range(0, count, 100):
                c = profile_misfit(anchors, grid, np.log(ranges[k:k + 100]), w)
                parts.append((c[inside].min(axis=0) - c.min(axis=0)) / SHADOW_LN**2)
            out[name] = np.concatenate(parts)
        return out

    nulls = [ratios(e, null_trials, (seed, 11, int(e[0]), int(e[1]))) for e in NULLS]
    alternatives = [ratios((150.0, -s), trials, (seed, 9, int(s))) for s in SOUTH_M]
    kind = "bins" if binned else "waypoints"
    for name in ("i.i.d.", "whitened"):
        q = [float(np.quantile(n[name], 0.99)) for n in nulls]
        print(f"  {kind}, {name}: 99 % of the null LR " + ", ".join(
            f"{e[0]:.0f},{e[1]:.0f}: {v:.2f}" for e, v in zip(NULLS, q, strict=True)))
        for label, threshold in (("edge", q[0]), ("worst null", max(q))):
            print(f"    power at the {label}'s threshold {threshold:.2f}: " + ", ".join(
                f"{s:.0f} m {np.mean(a[name] > threshold):.3f}"
                for s, a in zip(SOUTH_M, alternatives, strict=True)))


class InstrumentedProblem(ChannelProblem):
    """A ChannelProblem whose outside test is taken apart (the steps of
    ``ChannelProblem._outside``, its helpers and ``ml_channel._identified`` reused)."""

    def test_parts(self, decorrelation_m: float | None) -> dict[str, npt.NDArray[Any]]:
        """The pieces of the outside test of every row fitted from the survey's centre."""
        rows = len(self.z_t)
        starts = AREA.clip(np.stack([np.full((rows, 2), 150.0), self._strongest()]))
        out = self._fit(kernel_array(starts), np.full(rows, np.nan), np.ones(rows, bool),
                        _box(AREA))
        position, scale_col, cost_col = kernel.FIT_POSITION, kernel.FIT_SCALE, kernel.FIT_COST
        uv = AREA.to_local(out[:, position])
        low, high = uv <= EDGE_TOLERANCE_M, uv >= np.array(
            [AREA.width_m, AREA.height_m]) - EDGE_TOLERANCE_M
        edge = (low | high).any(axis=1) & (_identified(out) == NoFix.FIX)
        free = self._fit(kernel_array(np.concatenate([out[None, :, position], starts])),
                         kernel_array(out[:, scale_col]), edge, np.empty(0))
        tried = edge & ~AREA.contains(free[:, position], 0.0) & np.isfinite(free[:, cost_col])
        cost = np.full(rows, np.nan)
        kernel.profile_costs(self._anchors, self._log_range, self._weight, self.z_t, self.count,
                             kernel_array(out[:, position]), kernel_array(free[:, scale_col]),
                             np.require(tried, requirements=["C", "W"]), cost)
        identified = tried & (_identified(free) == NoFix.FIX)
        cov, info, used = self.sandwich(free, identified, decorrelation_m)
        at_free = _divisor(info, cov)
        # at the constrained fit, with the dc the refit's residuals give where it has one
        dc = np.where(np.isfinite(used), used, np.nan if decorrelation_m is None
                      else decorrelation_m)
        cov_c, info_c = np.full((rows, 4, 4), np.nan), np.full((rows, 2, 2), np.nan)
        sandwich_rows(self._anchors, self._spans, self._log_range, self._weight, self.z_t,
                      self.count, kernel_array(out), kernel_array(dc),
                      np.require(edge, requirements=["C", "W"]), cov_c, info_c,
                      np.full(rows, np.nan), np.empty(0), np.array([np.nan, 0.0]))
        return {"edge": edge, "tried": tried, "identified": identified,
                "ratio": 2.0 * (cost - free[:, cost_col]),
                "free_north": free[:, kernel.FIT_NORTH],
                "at_free": at_free, "at_constrained": _divisor(info_c, cov_c)}


def _divisor(info: FloatArray, cov: FloatArray) -> FloatArray:
    """The mean eigenvalue of C V (floored at 1), as the outside test divides by."""
    return np.maximum(np.trace(info @ np.nan_to_num(cov[:, :2, :2]), axis1=1, axis2=2) / 2.0,
                      1.0)


def inside_the_test(trials: int, null_trials: int, seed: int) -> None:
    """Section 3: ML-CH's test taken apart, as flown and with the two changes."""
    for dc in (DECORRELATION_M, None):
        print(f"  waypoints, dc {'given' if dc else 'fitted'}:")
        runs = {}
        for label, emitter, count, key in (
                *((f"null {e[0]:.0f},{e[1]:.0f}", e, null_trials, (seed, 11, int(e[0]),
                                                                     int(e[1])))
                  for e in NULLS),
                *((f"{s:.0f} m", (150.0, -s), trials, (seed, 9, int(s))) for s in SOUTH_M)):
            anchors, ranges, spans = readings(np.array([*emitter, 0.0]), count, key,
                                              decorrelation_m=DECORRELATION_M, binned=False)
            problem = InstrumentedProblem.of(anchors, ranges, 0.0, spans_m=spans)
            runs[label] = problem.test_parts(dc)
        south = [k for k in runs if not k.startswith("null")]
        print("    of the edge fits, refit run away (not tested): " + ", ".join(
            f"{k} {np.mean((r['edge'] & ~r['identified'])[r['edge']]):.2f}" for k, r in
            runs.items() if k in south))
        print("    the tested refits' median north: " + ", ".join(
            f"{k} {np.median(r['free_north'][r['identified']]):.0f} m" for k, r in runs.items()
            if k in south))
        print("    median divisor at the refit / at the constrained fit: " + ", ".join(
            f"{k} {np.median(r['at_free'][r['identified']]):.2f} / "
            f"{np.median(r['at_constrained'][r['identified']]):.2f}" for k, r in runs.items()))
        for name, divisor, tested in (("as flown", "at_free", "identified"),
                                      ("divisor at the constrained fit", "at_constrained",
                                       "identified"),
                                      ("and the runaway refits tested", "at_constrained",
                                       "tried")):
            calls = {k: np.mean(r[tested] & (r["ratio"] / r[divisor] > OUTSIDE_THRESHOLD))
                     for k, r in runs.items()}
            print(f"    {name:>30}: " + ", ".join(f"{k} {v:.3f}" for k, v in calls.items()))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=500)
    ap.add_argument("--null-trials", type=int, default=2000)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--smoke", action="store_true",
                    help="a few trials: checks that the script runs (its figures mean nothing)")
    args = ap.parse_args()
    trials, null_trials = (8, 8) if args.smoke else (args.trials, args.null_trials)
    if args.smoke:
        print("smoke run: it checks that the script runs; its figures mean nothing")
    print(f"== 1. noise-free non-centrality of an emitter D m south (sigma {SIGMA_DB:g} dB, "
          f"dc {DECORRELATION_M:g} m) ==")
    for binned in (False, True):
        information(binned)
    print(f"\n== 2. the oracle likelihood ratio ({null_trials} trials a null emitter, "
          f"{trials} a southern one, seed {args.seed}) ==")
    for binned in (False, True):
        oracle(binned, trials, null_trials, args.seed)
    print(f"\n== 3. ML-CH's test from the inside (threshold {OUTSIDE_THRESHOLD}) ==")
    inside_the_test(trials, null_trials, args.seed)


if __name__ == "__main__":
    main()
