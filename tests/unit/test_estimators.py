"""The estimators beyond the paper (WLLS, ML, ML-PL0, HYBRID) and the area constraint, against
independent references: scipy's least_squares, a direct weighted lstsq and the CRLB."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy.optimize import least_squares

from companion.channel import PathLossModel
from companion.localization import (
    History,
    NoFix,
    SolverOptions,
    Tracker,
    make_strategy,
    ml_kernel,
)
from companion.localization.area import AreaBox
from companion.localization.bounds import crlb_m
from companion.localization.ml import MlProblem, pl0_correction_db, refine_ml
from companion.localization.warmup import warm_up
from companion.mission import SurveyArea, area_corners_enu_m, parallel_track_enu_m

SURVEY = SurveyArea(width_m=300, height_m=300, track_spacing_m=30, waypoint_spacing_m=30)
AREA = AreaBox.from_corners(area_corners_enu_m(SURVEY))
TARGET = np.array([137.0, 101.0, 0.0])


@pytest.fixture
def lawnmower() -> np.ndarray:
    return parallel_track_enu_m(SURVEY, 20.0)


def _shadowed(true_m: np.ndarray, sigma_db: float, shape: tuple[int, ...],
              seed: int = 5) -> np.ndarray:
    """Measured distances under log-normal shadowing (eq. 1 inverted), alpha = 2."""
    rng = np.random.default_rng(seed)
    return true_m * np.exp(-rng.normal(0.0, sigma_db, (*shape, len(true_m))) * math.log(10) / 20)


def _fly(name: str, waypoints: np.ndarray, ranges: np.ndarray,
         options: SolverOptions) -> list:
    tracker = Tracker(make_strategy(name), "DRL", options, ranges.shape[:-1])
    return [tracker.update(History(waypoints[:n], ranges[..., :n]))
            for n in range(1, len(waypoints) + 1)]


def test_ml_matches_scipy_least_squares_on_noisy_readings(lawnmower: np.ndarray) -> None:
    anchors = lawnmower[:50]
    ranges = _shadowed(np.linalg.norm(anchors - TARGET, axis=1), 4.0, (20,))
    fit = refine_ml(anchors, ranges, (np.tile([150.0, 150.0, 0.0], (20, 1)),), 0.0)
    assert fit.ok.all()

    def residuals(xy: np.ndarray, rho: np.ndarray) -> np.ndarray:
        d = np.linalg.norm(anchors - np.array([xy[0], xy[1], 0.0]), axis=1)
        return np.log(d) - np.log(rho)

    for i in range(20):
        ref = least_squares(residuals, [150.0, 150.0], args=(ranges[i],), xtol=1e-12,
                            ftol=1e-12, gtol=1e-12).x
        np.testing.assert_allclose(fit.position_enu_m[i, :2], ref, atol=5e-3)


def test_ml_grown_anchor_by_anchor_equals_ml_built_whole(lawnmower: np.ndarray) -> None:
    # the estimators grow their problem one anchor at a time (past its capacity, with missing
    # readings), solving at each from the previous estimate, whose local model the problem
    # keeps (PL0 known); the same anchors given at once must give the same fit
    anchors = lawnmower[:45]
    ranges = _shadowed(np.linalg.norm(anchors - TARGET, axis=1), 4.0, (6,))
    ranges[:, ::7] = np.nan
    for unknown_pl0 in (False, True):
        grown = MlProblem.growing((6,), 0.0, capacity=4)
        previous = np.tile([150.0, 150.0, 0.0], (6, 1))
        for n, (anchor, column) in enumerate(zip(anchors, ranges.T, strict=True), start=1):
            grown.add(anchor, column)
            start = previous
            if n >= 4:
                fit = grown.solve((start,), area=AREA, unknown_pl0=unknown_pl0)
                previous = np.where(fit.ok[:, None], fit.position_enu_m, previous)
        whole = refine_ml(anchors, ranges, (start,), 0.0, area=AREA, unknown_pl0=unknown_pl0)
        assert whole.ok.all()
        np.testing.assert_array_equal(fit.no_fix, whole.no_fix)
        np.testing.assert_allclose(fit.position_enu_m, whole.position_enu_m, atol=1e-9)
        np.testing.assert_allclose(fit.log_bias, whole.log_bias, atol=1e-12)
        np.testing.assert_allclose(fit.cost, whole.cost, rtol=1e-12)


def test_ml_rmse_approaches_the_crlb_as_trials_grow(lawnmower: np.ndarray) -> None:
    truth = np.linalg.norm(lawnmower - TARGET, axis=1)
    bound = float(crlb_m(lawnmower, TARGET, 2.0, 4.0))
    ratios = []
    for trials in (50, 4000):
        ranges = _shadowed(truth, 4.0, (trials,), seed=trials)
        fit = refine_ml(lawnmower, ranges, (np.tile(TARGET + [20.0, -15.0, 0.0], (trials, 1)),),
                        0.0)
        error = fit.position_enu_m - TARGET
        ratios.append(math.sqrt(float(np.mean(np.sum(error**2, axis=1)))) / bound)
    # ML is asymptotically efficient: with 121 anchors its RMSE is the bound, within the
    # Monte Carlo error of 4000 trials (~1.1 %) and the small-sample bias
    assert abs(ratios[1] - 1.0) < 0.06
    assert abs(ratios[1] - 1.0) < abs(ratios[0] - 1.0) + 0.02


def test_unknown_pl0_variant_recovers_the_transmit_power(lawnmower: np.ndarray) -> None:
    true_channel = PathLossModel(tx_power_dbm=20.0, pl0_db=46.0, shadowing_sigma_db=1.0)
    assumed = dataclasses.replace(true_channel, pl0_db=40.0)  # 6 dB off
    rng = np.random.default_rng(2)
    rssi = true_channel.sample_rssi_dbm(np.linalg.norm(lawnmower - TARGET, axis=1), rng)
    ranges = assumed.distance_m(rssi)
    known = refine_ml(lawnmower, ranges, (np.array([150.0, 150.0, 0.0]),), 0.0)
    joint = refine_ml(lawnmower, ranges, (np.array([150.0, 150.0, 0.0]),), 0.0,
                      unknown_pl0=True)
    assert float(pl0_correction_db(joint.log_bias, 2.0)) == pytest.approx(6.0, abs=0.5)
    assert np.linalg.norm(joint.position_enu_m - TARGET) < 5.0
    assert np.linalg.norm(joint.position_enu_m - TARGET) < np.linalg.norm(
        known.position_enu_m - TARGET)


def test_area_constraint_picks_the_right_side_of_the_first_row(lawnmower: np.ndarray) -> None:
    row = lawnmower[:11]  # the first track, along the area's south edge
    ranges = _shadowed(np.linalg.norm(row - TARGET, axis=1), 1.0, (200,))
    constrained = SolverOptions(area=AREA)
    for name in ("WLLS", "ML"):
        final = _fly(name, row, ranges, constrained)[-1]
        assert final.fix.ok.all(), name
        assert (final.fix.position_enu_m[:, 1] > 0).all(), name  # north of the row: inside
        assert np.median(np.abs(final.fix.position_enu_m[:, 1] - TARGET[1])) < 15.0
        unconstrained = _fly(name, row, ranges, SolverOptions())[-1]
        assert (unconstrained.fix.no_fix == NoFix.COLLINEAR).all(), name


def test_a_row_through_the_middle_of_the_area_stays_ambiguous(lawnmower: np.ndarray) -> None:
    middle = lawnmower[55:66]  # the sixth track, y = 150: both mirror points are inside
    assert np.ptp(middle[:, 1]) == 0
    ranges = np.linalg.norm(middle - TARGET, axis=1)
    final = _fly("WLLS", middle, ranges, SolverOptions(area=AREA))[-1]
    assert int(final.fix.no_fix) == NoFix.COLLINEAR


def test_ml_estimates_stay_inside_the_area(lawnmower: np.ndarray) -> None:
    edge_target = np.array([0.0, 280.0, 0.0])
    ranges = _shadowed(np.linalg.norm(lawnmower[:40] - edge_target, axis=1), 6.0, (300,))
    final = _fly("ML", lawnmower[:40], ranges, SolverOptions(area=AREA))[-1]
    assert final.fix.ok.mean() > 0.95
    assert AREA.contains(final.fix.position_enu_m[final.fix.ok]).all()


def test_wlls_equals_a_direct_weighted_least_squares(lawnmower: np.ndarray) -> None:
    anchors = lawnmower[:30]
    ranges = _shadowed(np.linalg.norm(anchors - TARGET, axis=1), 3.0, ())
    final = _fly("WLLS", anchors, ranges, SolverOptions())[-1]
    # rows [-2x, -2y, 1] [x, y, R] = h^2 - |a|^2 about the first anchor, weights 1 / rho^4
    a = anchors[:, :2] - anchors[0, :2]
    rows = np.column_stack([-2 * a, np.ones(len(a))])
    rhs = ranges**2 - anchors[:, 2] ** 2 - np.sum(a**2, axis=1)
    sqrt_w = 1.0 / ranges**2
    solution = np.linalg.lstsq(rows * sqrt_w[:, None], rhs * sqrt_w, rcond=None)[0]
    np.testing.assert_allclose(final.fix.position_enu_m[:2], solution[:2] + anchors[0, :2],
                               atol=1e-6)


def test_hybrid_names_the_chosen_candidates_anchors_live(lawnmower: np.ndarray) -> None:
    ranges = _shadowed(np.linalg.norm(lawnmower - TARGET, axis=1), 4.0, ())
    tracker = Tracker(make_strategy("HYBRID"), "DRL", SolverOptions(area=AREA))
    chosen = set()
    for n in range(1, len(lawnmower) + 1):
        step = tracker.update(History(lawnmower[:n], ranges[:n]))
        pick = str(tracker.strategy.chosen)  # type: ignore[attr-defined]
        chosen.add(pick)
        if pick in ("CLS", "CHLM"):
            assert step.selection is not None
            assert step.selection.indices is not None
            assert len(step.selection.indices) <= 5
        elif pick in ("ML", "WLLS"):
            assert step.selection is not None
            assert step.selection.indices is None
    assert "ML" in chosen
    assert np.linalg.norm(step.estimate_enu_m - TARGET) < 3 * float(
        crlb_m(lawnmower, TARGET, 2.0, 4.0))


def test_the_warmed_up_solver_compiles_nothing_more_in_flight_or_in_batch(
        lawnmower: np.ndarray) -> None:
    # fly warms the compiled solver up before the vehicle streams; a second specialisation
    # (a read-only or strided array) would compile again at the first live estimate
    warm_up()
    kernels = (ml_kernel.solve_rows, ml_kernel.costs)
    compiled = [len(k.signatures) for k in kernels]
    ranges = np.linalg.norm(lawnmower[:20] - TARGET, axis=1)
    _fly("ML-PL0", lawnmower[:20], ranges, SolverOptions(area=AREA))  # live: batch ()
    _fly("HYBRID", lawnmower[:20], np.tile(ranges, (3, 1)), SolverOptions())  # a batch
    refine_ml(np.broadcast_to(lawnmower[:20], (3, 20, 3)), np.tile(ranges, (3, 1)),
              (np.broadcast_to(TARGET, (3, 3)),), np.zeros(3), weights=np.ones((3, 20)))
    assert [len(k.signatures) for k in kernels] == compiled


def test_ml_ch_follows_an_emitter_outside_the_survey_once_found(lawnmower: np.ndarray) -> None:
    """An emitter 110 m south of the survey: once ML-CH's test finds it outside, its later fits
    leave the area constraint (no fall back to the edge as anchors come in), it stays reported
    outside towards S, and it ends as near the truth as its own predicted error says (every
    anchor lies north of it, so range scale and distance trade off: 4-21 m over seeds 0-5,
    predicted 11-15 m RMS)."""
    target = np.array([150.0, -110.0, 0.0])
    anchors = np.vstack([lawnmower[:, :2].T, np.full(len(lawnmower), 40.0)]).T
    true_m = np.linalg.norm(anchors - target, axis=1)
    rng = np.random.default_rng(3)
    # true exponent 3 while alpha = 2 is assumed, 1 dB of shadowing
    ranges = true_m ** 1.5 * 10 ** (rng.normal(0.0, 1.0, len(true_m)) / 20.0)
    tracker = Tracker(make_strategy("ML-CH"), "DRL", SolverOptions(area=AREA), (), 0.0)
    directions = []
    for n in range(1, len(ranges) + 1):
        step = tracker.update(History(anchors[:n], ranges[:n]))
        directions.append(tracker.strategy.outside_direction())
    first = next(i for i, d in enumerate(directions) if d is not None)
    assert first < 60
    assert set(directions[first:]) == {"S"}
    covariance = tracker.strategy.own_covariance_m2()
    assert covariance is not None
    predicted_m = math.sqrt(np.trace(covariance))
    error_m = float(np.linalg.norm(step.estimate_enu_m[:2] - target[:2]))
    assert error_m < 2.5 * predicted_m < 50.0
    assert not AREA.contains(step.estimate_enu_m)
