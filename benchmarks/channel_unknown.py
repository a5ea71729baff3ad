"""ML-CH (channel unknown) in a mismatched, correlated world: its error, the error it predicts
for itself and how often the truth falls inside its 95 % region. Prints figures, not a test.

    python benchmarks/channel_unknown.py [--trials 200] [--seed 1] [--smoke]

The world (``mismatched_readings``, a stand-in until companion/world.py lands): the paper's
121-waypoint survey at 20 m, a true exponent of 4 while the estimators assume 2, the true PL0
8 dB above the assumed, shadowing of 7 dB correlated between anchors as
sigma^2 exp(-|p_i - p_j| / dc) (Gudmundson), and optionally 10 % of the anchors in runs of
three dropped by 30 dB (an obstacle). Per case, over a 5 x 5 grid of interior targets:

* RMSE of ML (PL0 and exponent assumed), ML-PL0 and ML-CH (dc given, and estimated from
  the residuals); ML-CH's predicted RMS error (sqrt trace of its sandwich covariance);
* coverage: the fraction of trials whose error lies inside the 95 % ellipse of the predicted
  covariance (ML-CH's, and the i.i.d. CRLB's at the assumed exponent, the old claim);
* RMSE against the CRLB at the assumed exponent, i.i.d. (the old claim) and against the CRLB
  with PL0 and the exponent unknown and correlated shadowing (``bounds.channel_crlb_m``);
* the fitted exponent, PL0 correction and sigma.

Then the information of dense readings along the path (iid against correlated), and the
outside test: an emitter 60 m south of the survey, and emitters on its southern edge.
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np
import numpy.typing as npt

from companion.localization.area import AreaBox
from companion.localization.bounds import channel_crlb_m, crlb_m, horizontal_covariance_m2
from companion.localization.ml import refine_ml
from companion.localization.ml_channel import fit_channel
from companion.mission import SurveyArea, area_corners_enu_m, parallel_track_enu_m

FloatArray = npt.NDArray[np.float64]

SURVEY = SurveyArea(width_m=300, height_m=300, track_spacing_m=30, waypoint_spacing_m=30)
ALTITUDE_M = 20.0
ASSUMED_EXPONENT = 2.0
TRUE_EXPONENT = 4.0
PL0_ERROR_DB = 8.0
SIGMA_DB = 7.0
DECORRELATION_M = 30.0
CHI2_2_95 = 5.991
"""The 95 % point of chi^2 with 2 degrees of freedom: the ellipse of a 95 % region."""


def mismatched_readings(anchors_enu_m: FloatArray, targets_enu_m: FloatArray, trials: int,
                        rng: np.random.Generator, *, decorrelation_m: float,
                        outliers: bool) -> FloatArray:
    """Measured ranges (T, trials, S), metres, as the assumed eq. (1) (alpha = 2, PL0 as
    assumed) turns the readings of the true channel into distances: ln rho = (PL0 error) ln 10
    / 20 + 2 ln d - X ln 10 / 20, X ~ N(0, C), C = sigma^2 exp(-|p_i - p_j| / dc); with
    ``outliers`` 10 % of the anchors per trial, in runs of three, read 30 dB low."""
    size = len(anchors_enu_m)
    gaps = np.linalg.norm(anchors_enu_m[:, None] - anchors_enu_m[None], axis=-1)
    corr = np.exp(-gaps / decorrelation_m) if decorrelation_m > 0 else np.eye(size)
    factor = np.linalg.cholesky(SIGMA_DB**2 * corr + 1e-9 * np.eye(size))
    shadow = rng.standard_normal((len(targets_enu_m), trials, size)) @ factor.T
    if outliers:
        runs = size // 30  # 10 % of the anchors in runs of three
        first = rng.integers(0, size - 2, (len(targets_enu_m), trials, runs))
        hit = np.zeros(shadow.shape, dtype=bool)
        for k in range(3):
            np.put_along_axis(hit, first + k, True, axis=-1)
        shadow = shadow - 30.0 * hit
    d = np.linalg.norm(targets_enu_m[:, None, :] - anchors_enu_m[None], axis=-1)  # (T, S)
    loss_db = PL0_ERROR_DB + 10.0 * TRUE_EXPONENT * np.log10(d)[:, None, :] - shadow
    return np.asarray(10.0 ** (loss_db / (10.0 * ASSUMED_EXPONENT)))


def _coverage(error: FloatArray, cov: FloatArray) -> float:
    """Fraction of errors (N, 2) inside the 95 % ellipse of their covariances (N, 2, 2)."""
    ok = np.isfinite(cov).all(axis=(1, 2)) & np.isfinite(error).all(axis=1)
    m = np.einsum("ni,nij,nj->n", error[ok], np.linalg.inv(cov[ok]), error[ok])
    return float(np.mean(m <= CHI2_2_95)) if ok.any() else math.nan


def _rmse(error: FloatArray) -> float:
    return float(np.sqrt(np.nanmean(np.sum(error**2, axis=-1))))


def run_case(anchors: FloatArray, targets: FloatArray, area: AreaBox, trials: int,
             rng: np.random.Generator, *, decorrelation_m: float, outliers: bool) -> None:
    """One world: print every figure of the module docstring."""
    ranges = mismatched_readings(anchors, targets, trials, rng, decorrelation_m=decorrelation_m,
                                 outliers=outliers)
    truth = np.broadcast_to(targets[:, None, :], (*ranges.shape[:2], 3))
    start = (np.broadcast_to(area.from_local(np.array([150.0, 150.0])).tolist() + [0.0],
                             truth.shape),)
    label = (f"dc {decorrelation_m:.0f} m" if decorrelation_m > 0 else "independent") + (
        ", 10 % 30 dB drops" if outliers else "")
    print(f"\n== {label} ==")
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
        fit = fit_channel(anchors, ranges, start, 0.0, area=area, decorrelation_m=dc)
        took = time.perf_counter() - t0
        error = (fit.position_enu_m - truth)[..., :2].reshape(-1, 2)
        predicted = float(np.sqrt(np.nanmean(fit.predicted_error_m() ** 2)))
        rmse = _rmse(error)
        print(f"{name:>16}: RMSE {rmse:6.2f} m, predicted {predicted:6.2f} m, 95 % coverage "
              f"{_coverage(error, fit.covariance_m2.reshape(-1, 2, 2)):.3f}; "
              f"RMSE/claimed CRLB {rmse / naive_rms:.1f}x, RMSE/channel CRLB "
              f"{rmse / bound:.2f}x ({bound:.2f} m); no fix {np.mean(~fit.ok):.3f}; "
              f"{1e6 * took / fit.ok.size:.0f} us a fit")
        if dc is None:
            print(f"{'':>16}  exponent {np.nanmean(fit.exponent(ASSUMED_EXPONENT)):.2f} +- "
                  f"{np.nanstd(fit.exponent(ASSUMED_EXPONENT)):.2f} (true {TRUE_EXPONENT}), PL0 "
                  f"correction {np.nanmean(fit.pl0_correction_db(ASSUMED_EXPONENT)):.1f} +- "
                  f"{np.nanstd(fit.pl0_correction_db(ASSUMED_EXPONENT)):.1f} dB (true "
                  f"{PL0_ERROR_DB}), sigma {np.nanmean(fit.sigma_db(ASSUMED_EXPONENT)):.1f} dB "
                  f"(true {SIGMA_DB}), dc fitted {np.nanmedian(fit.decorrelation_m):.0f} m")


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


def outside_test(anchors: FloatArray, area: AreaBox, trials: int,
                 rng: np.random.Generator) -> None:
    """How often an emitter south of the survey is called outside (and S), and one on the
    southern edge wrongly so."""
    print("\n== outside the survey (dc 30 m) ==")
    for label, target in (("60 m south", [150.0, -60.0, 0.0]), ("on the south edge",
                                                                [150.0, 0.0, 0.0])):
        targets = np.array([target])
        ranges = mismatched_readings(anchors, targets, trials, rng,
                                     decorrelation_m=DECORRELATION_M, outliers=False)
        start = (np.full((*ranges.shape[:2], 3), [150.0, 150.0, 0.0]),)
        fit = fit_channel(anchors, ranges, start, 0.0, area=area, covariance=False,
                          decorrelation_m=DECORRELATION_M)
        south = np.mean(fit.direction() == "S")
        error = np.linalg.norm((fit.position_enu_m - targets[:, None])[..., :2], axis=-1)
        print(f"  {label:>18}: called outside {np.mean(fit.outside):.3f}, towards S "
              f"{south:.3f}; median error of the reported estimate {np.nanmedian(error):.1f} m")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=200)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--smoke", action="store_true",
                    help="a few trials: checks that the script runs (its figures mean nothing)")
    args = ap.parse_args()
    trials = 4 if args.smoke else args.trials
    if args.smoke:
        print("smoke run: it checks that the script runs; its figures mean nothing")
    rng = np.random.default_rng(args.seed)
    anchors = parallel_track_enu_m(SURVEY, ALTITUDE_M)
    area = AreaBox.from_corners(area_corners_enu_m(SURVEY))
    grid = np.linspace(30.0, 270.0, 5)
    targets = np.array([[e, n, 0.0] for e in grid for n in grid])
    print(f"{len(anchors)} anchors, {len(targets)} targets x {trials} trials; true exponent "
          f"{TRUE_EXPONENT}, assumed {ASSUMED_EXPONENT}; PL0 {PL0_ERROR_DB} dB off; sigma "
          f"{SIGMA_DB} dB")
    for dc, outliers in ((0.0, False), (DECORRELATION_M, False), (DECORRELATION_M, True)):
        run_case(anchors, targets, area, trials, rng, decorrelation_m=dc, outliers=outliers)
    dense_information()
    outside_test(anchors, area, trials * 5, rng)


if __name__ == "__main__":
    main()
