"""ML-CH (channel unknown) in a mismatched, correlated world: its error, the error it predicts
for itself and how often the truth falls inside its 95 % region. Prints figures, not a test.

    python benchmarks/studies/channel_unknown.py [--trials 100] [--seed 1]
        [--target-offset-m 0] [--smoke]

The world is :class:`companion.world.SimulatedWorld` (the draws ``companion simulate`` makes):
the paper's survey at 20 m, a true exponent of 4 while the estimators assume 2, the true PL0
8 dB above the assumed, 7 dB of shadowing (independent, or Gudmundson-correlated over
dc = 30 m as the random-Fourier-feature field), an isotropic antenna, no sensitivity limit;
optionally 10 % of the anchors in runs of three read 30 dB low (an obstacle). Anchors either
at the 121 waypoints (30 m apart) or as 10 m bins of continuous readings every metre of the
path (``binning.bin_by_travel``, 361 bins, their spans passed as ``spans_m``). Per case, over
a 5 x 5 grid of interior targets (shifted by ``--target-offset-m`` east and north: with another
seed, the held-out check of ``ml_channel.correlogram.DC_SAFETY_FACTOR``, fitted at seed 1,
offset 0):

* RMSE of ML (PL0 and exponent assumed), ML-PL0 and ML-CH (dc given, and estimated from
  the residuals); ML-CH's predicted RMS error (sqrt trace of its sandwich covariance);
* coverage: the fraction of trials whose error lies inside the 95 % ellipse of the predicted
  covariance (ML-CH's, grown to the profile likelihood's region, and its sandwich alone; the
  i.i.d. CRLB's at the assumed exponent, the old claim);
* RMSE against the CRLB at the assumed exponent, i.i.d. (the old claim) and against the CRLB
  with PL0 and the exponent unknown and correlated shadowing (``bounds.channel_crlb_m``);
* the fitted exponent, PL0 correction, sigma and dc.

Then the information of dense readings along the path (iid against correlated), the outside
test (emitters 0-200 m south of the survey: the called-outside rate; 0 m is the edge, a false
call) for waypoints and bins, and the cost of ML-CH's covariance at 400 bins (the sandwich
alone and the region grown, the same run).
"""

from __future__ import annotations

import argparse
import functools
import itertools
import math
import time
from unittest import mock

import numpy as np
import numpy.typing as npt

from companion.channel import PathLossModel
from companion.localization.area import AreaBox
from companion.localization.binning import bin_by_travel
from companion.localization.bounds import channel_crlb_m, crlb_m, horizontal_covariance_m2
from companion.localization.circular_error import inside_ellipse
from companion.localization.fix import SolverOptions
from companion.localization.ml import refine_ml
from companion.localization.ml_channel import ChannelProblem, fit_channel
from companion.localization.ml_channel.correlogram import DC_SAFETY_FACTOR
from companion.localization.strategies import History, make_strategy
from companion.localization.tracker import Tracker
from companion.mission import SurveyArea, area_corners_enu_m, parallel_track_enu_m
from companion.world import SimulatedWorld

FloatArray = npt.NDArray[np.float64]

SURVEY = SurveyArea(width_m=300, height_m=300, track_spacing_m=30, waypoint_spacing_m=30)
ALTITUDE_M = 20.0
ASSUMED_EXPONENT = 2.0
TRUE_EXPONENT = 4.0
PL0_ERROR_DB = 8.0
SIGMA_DB = 7.0
DECORRELATION_M = 30.0
READING_STEP_M = 1.0
"""Continuous readings every metre of the path (10 Hz at 10 m/s)."""
BIN_M = 10.0
ASSUMED = PathLossModel(tx_power_dbm=20.0, pl0_db=40.0, exponent=ASSUMED_EXPONENT,
                        shadowing_sigma_db=SIGMA_DB)


def world(decorrelation_m: float) -> SimulatedWorld:
    """The true world: eq. (1) with n = 4 and PL0 8 dB above the assumed, no noise floor."""
    true = PathLossModel(tx_power_dbm=ASSUMED.tx_power_dbm,
                         pl0_db=ASSUMED.pl0_db + PL0_ERROR_DB, exponent=TRUE_EXPONENT,
                         shadowing_sigma_db=SIGMA_DB)
    return SimulatedWorld(channel=true, decorrelation_m=decorrelation_m)


def densify(waypoints_enu_m: FloatArray, step_m: float) -> FloatArray:
    """Positions (N, 3) every ``step_m`` metres (about) along the legs between waypoints."""
    points = [waypoints_enu_m[:1]]
    for a, b in itertools.pairwise(waypoints_enu_m):
        k = max(round(float(np.linalg.norm(b - a)) / step_m), 1)
        points.append(a + (b - a) * (np.arange(1, k + 1) / k)[:, None])
    return np.concatenate(points)


def readings(target_enu_m: FloatArray, trials: int, key: tuple[int, ...], *,
             decorrelation_m: float, binned: bool) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Anchors (S, 3), the ranges (trials, S), metres, the assumed eq. (1) makes of the world's
    readings, and the anchors' spans (S,), metres of travel: at the waypoints (points, 0), or
    binned per ``BIN_M`` of continuous readings."""
    waypoints = parallel_track_enu_m(SURVEY, ALTITUDE_M)
    points = densify(waypoints, READING_STEP_M) if binned else waypoints
    draw = world(decorrelation_m).draw(target_enu_m, field_key=key, batch=(trials,))
    ranges = ASSUMED.distance_m(draw.rssi_dbm(points))
    if not binned:
        return waypoints, ranges, np.zeros(len(waypoints))
    bins = [bin_by_travel(points, row, BIN_M) for row in ranges]
    return bins[0].positions_enu_m, np.stack([b.ranges_m for b in bins]), bins[0].spans_m


def with_drops(ranges_m: FloatArray, rng: np.random.Generator) -> FloatArray:
    """10 % of each trial's anchors, in runs of three, read 30 dB low (ranges x 10^1.5)."""
    size = ranges_m.shape[-1]
    first = rng.integers(0, size - 2, (len(ranges_m), size // 30))
    hit = np.zeros(ranges_m.shape, dtype=bool)
    for k in range(3):
        np.put_along_axis(hit, first + k, True, axis=-1)
    return np.where(hit, ranges_m * 10.0 ** (30.0 / (10.0 * ASSUMED_EXPONENT)), ranges_m)


def _coverage(error: FloatArray, cov: FloatArray) -> float:
    """Fraction of errors (N, 2) inside the 95 % ellipse of their covariances (N, 2, 2)."""
    ok = np.isfinite(cov).all(axis=(1, 2)) & np.isfinite(error).all(axis=1)
    return float(np.mean(inside_ellipse(error[ok], cov[ok]))) if ok.any() else math.nan


def _rmse(error: FloatArray) -> float:
    return float(np.sqrt(np.nanmean(np.sum(error**2, axis=-1))))


def run_case(targets: FloatArray, area: AreaBox, trials: int, seed: int, *,
             decorrelation_m: float, outliers: bool, binned: bool) -> None:
    """One world and one kind of anchor: print every figure of the module docstring."""
    rng = np.random.default_rng([seed, 1])
    per_target = [readings(t, trials, (seed, int(decorrelation_m), k), binned=binned,
                           decorrelation_m=decorrelation_m) for k, t in enumerate(targets)]
    anchors, spans = per_target[0][0], per_target[0][2]
    ranges = np.stack([r for _, r, _ in per_target])
    if outliers:
        ranges = np.stack([with_drops(r, rng) for r in ranges])
    truth = np.broadcast_to(targets[:, None, :], (*ranges.shape[:2], 3))
    start = (np.broadcast_to(area.from_local(np.array([150.0, 150.0])).tolist() + [0.0],
                             truth.shape),)
    label = (f"dc {decorrelation_m:.0f} m" if decorrelation_m > 0 else "independent") + (
        ", 10 % 30 dB drops" if outliers else "")
    kind = f"{len(anchors)} bins of {BIN_M:.0f} m" if binned else f"{len(anchors)} waypoints"
    print(f"\n== {label}; {kind} ==")
    naive = horizontal_covariance_m2(anchors, truth, ASSUMED_EXPONENT, SIGMA_DB)
    naive_rms = float(np.sqrt(np.mean(crlb_m(anchors, targets, ASSUMED_EXPONENT, SIGMA_DB)**2)))
    bound = float(np.sqrt(np.mean(channel_crlb_m(anchors, targets, TRUE_EXPONENT, SIGMA_DB,
                                                 decorrelation_m) ** 2)))
    for name, unknown in (("ML", False), ("ML-PL0", True)):
        fit = refine_ml(anchors, ranges, start, 0.0, area=area, unknown_pl0=unknown)
        error = (fit.position_enu_m - truth)[..., :2].reshape(-1, 2)
        print(f"{name:>16}: RMSE {_rmse(error):6.2f} m  (CRLB claimed {naive_rms:.2f} m: "
              f"{_rmse(error) / naive_rms:.1f}x; claim's 95 % coverage "
              f"{_coverage(error, naive.reshape(-1, 2, 2)):.3f})")
    for name, dc in (("ML-CH, dc given", decorrelation_m), ("ML-CH, dc fitted", None)):
        t0 = time.perf_counter()
        channel = fit_channel(anchors, ranges, start, 0.0, area=area, decorrelation_m=dc,
                              spans_m=spans)
        took = time.perf_counter() - t0
        error = (channel.position_enu_m - truth)[..., :2].reshape(-1, 2)
        predicted = float(np.sqrt(np.nanmean(channel.predicted_error_m() ** 2)))
        rmse = _rmse(error)
        print(f"{name:>16}: RMSE {rmse:6.2f} m, predicted {predicted:6.2f} m (median "
              f"{np.nanmedian(channel.predicted_error_m()):.2f}), 95 % coverage "
              f"{_coverage(error, channel.covariance_m2.reshape(-1, 2, 2)):.3f} (the sandwich "
              f"alone {_coverage(error, channel.sandwich_covariance_m2.reshape(-1, 2, 2)):.3f}); "
              f"RMSE/claimed CRLB {rmse / naive_rms:.1f}x, RMSE/channel CRLB "
              f"{rmse / bound:.2f}x ({bound:.2f} m); no fix {np.mean(~channel.ok):.3f}; "
              f"{1e6 * took / channel.ok.size:.0f} us a fit")
        if dc is None:
            fitted = channel.decorrelation_m[np.isfinite(channel.decorrelation_m)]
            q25, q50, q75 = np.quantile(fitted, [0.25, 0.5, 0.75])
            exponent = channel.exponent(ASSUMED_EXPONENT)
            correction = channel.pl0_correction_db(ASSUMED_EXPONENT)
            print(f"{'':>16}  exponent {np.nanmean(exponent):.2f} +- "
                  f"{np.nanstd(exponent):.2f} (true {TRUE_EXPONENT}), PL0 "
                  f"correction {np.nanmean(correction):.1f} +- "
                  f"{np.nanstd(correction):.1f} dB (true "
                  f"{PL0_ERROR_DB}), sigma {np.nanmean(channel.sigma_db(ASSUMED_EXPONENT)):.1f} dB "
                  f"(true {SIGMA_DB}), dc used ({DC_SAFETY_FACTOR:g} x the correlogram's) "
                  f"median {q50:.1f} m, quartiles {q25:.1f}-{q75:.1f} m (true "
                  f"{decorrelation_m:g})")


def dense_information() -> None:
    """The CRLB of readings every 1, 5 and 30 m along the survey, independent and correlated."""
    print("\n== dense readings along the path (CRLB, PL0 and exponent unknown, target at "
          "(137, 101)) ==")
    for step in (30.0, 5.0, 1.0):
        path = parallel_track_enu_m(SurveyArea(width_m=300, height_m=300, track_spacing_m=30,
                                               waypoint_spacing_m=step), ALTITUDE_M)
        target = np.array([137.0, 101.0, 0.0])
        iid = float(channel_crlb_m(path, target, TRUE_EXPONENT, SIGMA_DB, 0.0))
        corr = float(channel_crlb_m(path, target, TRUE_EXPONENT, SIGMA_DB, DECORRELATION_M))
        print(f"  every {step:4.0f} m: {len(path):5d} readings, i.i.d. {iid:6.2f} m, "
              f"dc {DECORRELATION_M:.0f} m {corr:6.2f} m")


def outside_test(area: AreaBox, trials: int, seed: int) -> None:
    """How often an emitter 0-200 m south of the survey is called outside (0 m: on the south
    edge, inside, a false call), waypoints against bins, dc given and fitted."""
    print(f"\n== outside the survey (dc {DECORRELATION_M:.0f} m, {trials} trials a point) ==")
    for binned in (False, True):
        for dc in (DECORRELATION_M, None):
            rates = []
            for south in (0.0, 30.0, 60.0, 100.0, 150.0, 200.0):
                target = np.array([150.0, -south, 0.0])
                anchors, ranges, spans = readings(target, trials, (seed, 9, int(south)),
                                                  decorrelation_m=DECORRELATION_M,
                                                  binned=binned)
                start = (np.full((trials, 3), [150.0, 150.0, 0.0]),)
                fit = fit_channel(anchors, ranges, start, 0.0, area=area, covariance=False,
                                  decorrelation_m=dc, spans_m=spans)
                rates.append(f"{south:.0f} m {np.mean(fit.outside & (fit.direction() == 'S')):.3f}")
            kind = "bins" if binned else "waypoints"
            given = "dc given" if dc else "dc fitted"
            print(f"  {kind:>9}, {given}: called outside (S) at " + ", ".join(rates))


def covariance_cost(area: AreaBox) -> None:
    """Wall time of one live ML-CH solve at 400 bins, with and without its covariance."""
    anchors, ranges, spans = readings(np.array([137.0, 101.0, 0.0]), 1, (1, 2, 3),
                                      decorrelation_m=DECORRELATION_M, binned=True)
    more = np.concatenate([anchors, anchors[-39:] + [0.0, 5.0, 0.0]])[:400]
    rho = np.concatenate([ranges[0], ranges[0, -39:]])[:400]
    span = np.concatenate([spans, spans[-39:]])[:400]
    problem = ChannelProblem.of(more, rho, 0.0, spans_m=span)
    start = (np.array([150.0, 150.0, 0.0]),)
    print(f"\n== cost of a live solve at {len(more)} bins (best of 20) ==")
    for label, covariance, dc in (("no covariance", False, None),
                                  ("covariance, dc given", True, DECORRELATION_M),
                                  ("covariance, dc fitted", True, None)):
        best = {}
        for region in (False, True):
            best[region] = math.inf
            for _ in range(20):
                t0 = time.perf_counter()
                problem.solve(start, area=area, covariance=covariance, decorrelation_m=dc,
                              region=region)
                best[region] = min(best[region], time.perf_counter() - t0)
        grown = (f"; with the region grown {1e3 * best[True]:.2f} ms "
                 f"({best[True] / best[False]:.2f}x)" if covariance else "")
        print(f"  {label:>22}: {1e3 * best[False]:.2f} ms{grown}")
    live_update_cost(more, rho, span, area)


def live_update_cost(anchors: FloatArray, ranges: FloatArray, spans: FloatArray,
                     area: AreaBox) -> None:
    """Wall time of the live ML-CH estimator's update (the Tracker, covariance on, dc
    estimated: again only when anchors or scale move 10 %) at each of bins 361-400, with the
    region grown (as flown) and with the sandwich alone (``solve(region=False)`` patched in)."""
    options = SolverOptions(area=area, anchor_span_m=float(np.median(spans)))
    median = {}
    for region in (True, False):
        tracker = Tracker(make_strategy("ML-CH"), "DRL", options)
        took = []
        with mock.patch.object(ChannelProblem, "solve",
                               functools.partialmethod(ChannelProblem.solve, region=region)):
            for n in range(1, len(anchors) + 1):
                t0 = time.perf_counter()
                tracker.update(History(anchors[:n], ranges[:n]))
                if n > len(anchors) - 40:
                    took.append(time.perf_counter() - t0)
        ms = 1e3 * np.array(took)
        median[region] = float(np.median(ms))
        print(f"  live update, dc estimated, {'region grown' if region else 'sandwich alone'}, "
              f"bins {len(anchors) - 39}-{len(anchors)}: median {np.median(ms):.2f} ms, mean "
              f"{np.mean(ms):.2f} ms, max {np.max(ms):.2f} ms "
              f"({int(np.sum(ms > 2.0 * np.median(ms)))} of {len(ms)} re-estimated dc)")
    print(f"  the region's cost in the live update: {median[True] / median[False]:.2f}x the "
          f"median")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=100)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--target-offset-m", type=float, default=0.0,
                    help="shift the target grid east and north (metres): held-out targets")
    ap.add_argument("--smoke", action="store_true",
                    help="a few trials: checks that the script runs (its figures mean nothing)")
    args = ap.parse_args()
    trials = 4 if args.smoke else args.trials
    if args.smoke:
        print("smoke run: it checks that the script runs; its figures mean nothing")
    area = AreaBox.from_corners(area_corners_enu_m(SURVEY))
    grid = np.linspace(30.0, 270.0, 5) + args.target_offset_m
    targets = np.array([[e, n, 0.0] for e in grid for n in grid])
    print(f"{len(targets)} targets (grid offset {args.target_offset_m:g} m) x {trials} trials, "
          f"seed {args.seed}; true exponent {TRUE_EXPONENT}, assumed "
          f"{ASSUMED_EXPONENT}; PL0 {PL0_ERROR_DB} dB off; sigma {SIGMA_DB} dB; the world of "
          f"companion/world.py")
    for binned in (False, True):
        for dc, outliers in ((0.0, False), (DECORRELATION_M, False), (DECORRELATION_M, True)):
            run_case(targets, area, trials, args.seed, decorrelation_m=dc, outliers=outliers,
                     binned=binned)
    dense_information()
    outside_test(area, trials * 5, args.seed)
    covariance_cost(area)


if __name__ == "__main__":
    main()
