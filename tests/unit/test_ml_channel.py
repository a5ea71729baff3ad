"""ML-CH (position, PL0 and exponent unknown; Huber loss; sandwich covariance; the outside
test) and the CRLB with the channel unknown and correlated shadowing, against independent
references: scipy's least_squares, crlb_m, and simulated mismatched worlds."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from scipy.optimize import least_squares

from companion.channel import PathLossModel
from companion.localization import History, NoFix, SolverOptions, Tracker, make_strategy
from companion.localization.area import AreaBox
from companion.localization.binning import bin_by_travel
from companion.localization.bounds import channel_crlb_m, crlb_m
from companion.localization.ml_channel import ChannelProblem, fit_channel, kernel
from companion.localization.ml_channel.correlogram import DC_SAFETY_FACTOR
from companion.localization.ml_channel.region import grow_rows
from companion.localization.ml_channel.sandwich import sandwich_rows
from companion.localization.shadowing_correlation import segment_covariance
from companion.localization.warmup import warm_up
from companion.mission import SurveyArea, area_corners_enu_m, parallel_track_enu_m
from companion.world import SimulatedWorld

SURVEY = SurveyArea(width_m=300, height_m=300, track_spacing_m=30, waypoint_spacing_m=30)
AREA = AreaBox.from_corners(area_corners_enu_m(SURVEY))
TARGET = np.array([137.0, 101.0, 0.0])
CENTRE = np.array([150.0, 150.0, 0.0])


@pytest.fixture
def lawnmower() -> np.ndarray:
    return parallel_track_enu_m(SURVEY, 20.0)


def _world(anchors: np.ndarray, target: np.ndarray, trials: int, *, sigma_db: float,
           exponent: float = 4.0, pl0_error_db: float = 6.0, decorrelation_m: float = 0.0,
           seed: int = 3) -> np.ndarray:
    """Ranges (trials, S) the assumed channel (alpha = 2, PL0 as assumed) measures in a world
    of another exponent and PL0, shadowing sigma^2 exp(-|p_i - p_j| / dc) (a stand-in for the
    simulated world, companion/world.py)."""
    rng = np.random.default_rng(seed)
    size = len(anchors)
    gaps = np.linalg.norm(anchors[:, None] - anchors[None], axis=-1)
    corr = np.exp(-gaps / decorrelation_m) if decorrelation_m > 0 else np.eye(size)
    shadow = rng.standard_normal((trials, size)) @ np.linalg.cholesky(
        sigma_db**2 * corr + 1e-9 * np.eye(size)).T
    d = np.linalg.norm(anchors - target, axis=1)
    return 10.0 ** ((pl0_error_db + 10 * exponent * np.log10(d) - shadow) / 20.0)


ASSUMED = PathLossModel(tx_power_dbm=20.0, pl0_db=40.0, exponent=2.0)


def _real_world(points: np.ndarray, target: np.ndarray, trials: int, *, sigma_db: float,
                decorrelation_m: float, key: int) -> np.ndarray:
    """Ranges (trials, P) the assumed channel (alpha = 2, PL0 40 dB) measures at ``points`` in
    companion/world.py's world of n = 4, PL0 6 dB higher and Gudmundson-correlated shadowing
    (the draws ``companion simulate`` makes)."""
    true = PathLossModel(tx_power_dbm=20.0, pl0_db=46.0, exponent=4.0,
                         shadowing_sigma_db=sigma_db)
    draw = SimulatedWorld(channel=true, decorrelation_m=decorrelation_m).draw(
        target, field_key=(key,), batch=(trials,))
    return ASSUMED.distance_m(draw.rssi_dbm(points))


def _path(waypoints: np.ndarray, step_m: float) -> np.ndarray:
    """Positions every ``step_m`` (about) along the legs between ``waypoints`` (N, 3)."""
    legs = [waypoints[:1]]
    for a, b in itertools.pairwise(waypoints):
        k = max(round(float(np.linalg.norm(b - a)) / step_m), 1)
        legs.append(a + (b - a) * (np.arange(1, k + 1) / k)[:, None])
    return np.concatenate(legs)


def _starts(trials: int) -> tuple[np.ndarray]:
    return (np.tile(CENTRE, (trials, 1)),)


def inside_95(error: np.ndarray, cov: np.ndarray) -> np.ndarray:
    """True (N,) where the error (N, 2) lies inside the 95 % ellipse of its covariance."""
    return np.einsum("ni,nij,nj->n", error, np.linalg.inv(cov), error) <= 5.991


def test_recovers_the_exponent_and_pl0_under_mismatch(lawnmower: np.ndarray) -> None:
    ranges = _world(lawnmower, TARGET, 40, sigma_db=3.0)
    fit = fit_channel(lawnmower, ranges, _starts(40), 0.0, area=AREA, covariance=False)
    assert fit.ok.all()
    exponent, pl0 = fit.exponent(2.0), fit.pl0_correction_db(2.0)
    assert abs(exponent.mean() - 4.0) < 0.3
    assert np.mean(np.abs(exponent - 4.0) < 0.3) >= 0.9
    assert abs(pl0.mean() - 6.0) < 2.0
    assert abs(np.median(fit.sigma_db(2.0)) - 3.0) < 0.5
    error = np.linalg.norm(fit.position_enu_m - TARGET, axis=1)
    assert np.sqrt(np.mean(error**2)) < 2.0 * float(channel_crlb_m(lawnmower, TARGET, 4.0, 3.0))


def test_huber_loss_survives_ten_percent_of_30_db_drops(lawnmower: np.ndarray) -> None:
    trials = 20
    clean = _world(lawnmower, TARGET, trials, sigma_db=3.0)
    # a step drop: a run of 12 consecutive anchors (10 %) behind an obstacle, per trial
    first = np.random.default_rng(8).integers(0, len(lawnmower) - 12, trials)
    hit = np.abs(np.arange(len(lawnmower)) - first[:, None] - 5.5) < 6
    dropped = clean * np.where(hit, 10 ** (30 / 20), 1.0)  # 30 dB weaker: 31.6x the range
    robust = fit_channel(lawnmower, dropped, _starts(trials), 0.0, area=AREA, covariance=False)
    reference = fit_channel(lawnmower, clean, _starts(trials), 0.0, area=AREA,
                            covariance=False)

    def rmse(position: np.ndarray) -> float:
        return float(np.sqrt(np.mean(np.sum((position[:, :2] - TARGET[:2]) ** 2, axis=1))))

    # least squares on the same model, no robust loss (scipy, 4 parameters)
    def residuals(p: np.ndarray, rho: np.ndarray) -> np.ndarray:
        d = np.linalg.norm(lawnmower - np.array([p[0], p[1], 0.0]), axis=1)
        return np.log(rho) - p[2] - p[3] * np.log(d)

    plain = np.array([least_squares(residuals, [150.0, 150.0, 0.0, 1.0], args=(rho,)).x
                      for rho in dropped])
    assert robust.ok.all()
    assert rmse(robust.position_enu_m) < 2.0 * rmse(reference.position_enu_m) + 1.0
    assert rmse(plain) > 2.5 * rmse(robust.position_enu_m)  # 23.6 m against 7.0 m
    assert abs(np.median(robust.exponent(2.0)) - 4.0) < 0.5


def test_matches_scipy_least_squares_with_the_huber_loss(lawnmower: np.ndarray) -> None:
    ranges = _world(lawnmower, TARGET, 6, sigma_db=5.0, seed=11)
    ranges[:, ::9] *= 30.0  # some outliers, so the loss is not plain least squares
    fit = fit_channel(lawnmower, ranges, _starts(6), 0.0, covariance=False)
    assert fit.ok.all()
    for k, rho in enumerate(ranges):
        def residuals(p: np.ndarray, rho: np.ndarray = rho) -> np.ndarray:
            d = np.linalg.norm(lawnmower - np.array([p[0], p[1], 0.0]), axis=1)
            return np.log(rho) - p[2] - p[3] * np.log(d)

        # scipy's huber turns quadratic-to-linear at f_scale: our k times the fitted scale
        ref = least_squares(residuals, [150.0, 150.0, 0.0, 1.0], loss="huber",
                            f_scale=kernel.HUBER_K * float(fit.scale_ln[k]), xtol=1e-12,
                            ftol=1e-12, gtol=1e-12).x
        np.testing.assert_allclose(fit.position_enu_m[k, :2], ref[:2], atol=5e-3)
        np.testing.assert_allclose([fit.log_offset[k], fit.exponent_ratio[k]], ref[2:],
                                   atol=1e-4)


def test_grown_anchor_by_anchor_equals_built_whole(lawnmower: np.ndarray) -> None:
    ranges = _world(lawnmower, TARGET, 5, sigma_db=4.0)
    ranges[1, 7] = np.nan  # a lost reading
    grown = ChannelProblem.growing((5,), 0.0, capacity=4)
    for k, anchor in enumerate(lawnmower):
        grown.add(anchor, ranges[:, k])
    whole = ChannelProblem.of(lawnmower, ranges, 0.0)
    a = grown.solve(_starts(5), area=AREA, decorrelation_m=30.0)
    b = whole.solve(_starts(5), area=AREA, decorrelation_m=30.0)
    np.testing.assert_array_equal(a.position_enu_m, b.position_enu_m)
    np.testing.assert_array_equal(a.covariance_m2, b.covariance_m2)
    # the live estimator, warm-started at every anchor, lands where one whole fit does
    tracker = Tracker(make_strategy("ML-CH"), "DRL", SolverOptions(area=AREA))
    for n in range(1, len(lawnmower) + 1):
        step = tracker.update(History(lawnmower[:n], ranges[0, :n]))
    np.testing.assert_allclose(step.estimate_enu_m, b.position_enu_m[0], atol=1e-2)
    live = tracker.strategy.fit  # type: ignore[attr-defined]
    assert np.isfinite(live.covariance_m2).all()  # live: the covariance is computed
    assert abs(float(live.exponent(2.0)) - float(b.exponent(2.0)[0])) < 1e-3


def test_no_fix_where_the_channel_is_not_identifiable(lawnmower: np.ndarray) -> None:
    # every anchor at one distance (a circle about the target): a and b are one unknown
    angles = np.linspace(0, 2 * math.pi, 12, endpoint=False)
    ring = np.column_stack([TARGET[0] + 80 * np.cos(angles), TARGET[1] + 80 * np.sin(angles),
                            np.full(12, 20.0)])
    ranges = np.linalg.norm(ring - TARGET, axis=1) ** 2 * 1.3
    fit = fit_channel(ring, ranges, (TARGET + [5.0, 3.0, 0.0],), 0.0, covariance=False)
    assert int(fit.no_fix) in (NoFix.CHANNEL_UNIDENTIFIED, NoFix.COLLINEAR)
    # too few readings: four unknowns and a scale
    few = fit_channel(lawnmower[:5], np.linalg.norm(lawnmower[:5] - TARGET, axis=1),
                      (CENTRE,), 0.0)
    assert int(few.no_fix) == NoFix.TOO_FEW_ANCHORS
    # the first row is one line: no fix until the second begins
    tracker = Tracker(make_strategy("ML-CH"), "DRL", SolverOptions(area=AREA))
    ranges = np.linalg.norm(lawnmower - TARGET, axis=1) ** 2
    reasons = [int(tracker.update(History(lawnmower[:n], ranges[:n])).fix.no_fix)
               for n in range(1, 13)]
    assert set(reasons[5:11]) == {NoFix.COLLINEAR}
    assert reasons[11] == NoFix.FIX


def test_an_emitter_outside_the_survey_is_reported_outside_towards_it(
        lawnmower: np.ndarray) -> None:
    trials = 20
    for target, point in (([150.0, -90.0, 0.0], "S"), ([420.0, 150.0, 0.0], "E")):
        ranges = _world(lawnmower, np.array(target), trials, sigma_db=2.0)
        fit = fit_channel(lawnmower, ranges, _starts(trials), 0.0, area=AREA,
                          decorrelation_m=0.0)
        assert np.mean(fit.outside) >= 0.9
        assert set(fit.direction()[fit.outside]) == {point}
        # the reported estimate is the unconstrained one, near the emitter
        np.testing.assert_array_equal(fit.position_enu_m[fit.outside],
                                      fit.unconstrained_enu_m[fit.outside])
        error = np.linalg.norm(fit.position_enu_m[fit.outside, :2] - target[:2], axis=1)
        assert np.median(error) < 25.0
    # an emitter on the edge, inside: rarely called outside
    ranges = _world(lawnmower, np.array([150.0, 0.0, 0.0]), 100, sigma_db=2.0)
    fit = fit_channel(lawnmower, ranges, _starts(100), 0.0, area=AREA, covariance=False,
                      decorrelation_m=0.0)
    assert np.mean(fit.outside) <= 0.05
    assert (fit.direction()[~fit.outside] == "").all()


def test_predicted_region_covers_the_error_under_correlated_shadowing(
        lawnmower: np.ndarray) -> None:
    trials = 300
    ranges = _real_world(lawnmower, TARGET, trials, sigma_db=6.0, decorrelation_m=30.0, key=21)
    fit = fit_channel(lawnmower, ranges, _starts(trials), 0.0, area=AREA, decorrelation_m=30.0)
    error = (fit.position_enu_m - TARGET)[:, :2]
    assert 0.90 <= inside_95(error, fit.covariance_m2).mean() <= 0.99
    # the i.i.d. CRLB at the assumed exponent covers far less
    naive = float(crlb_m(lawnmower, TARGET, 2.0, 6.0))
    assert np.sqrt(np.mean(np.sum(error**2, axis=1))) > 0.5 * naive
    assert float(np.median(fit.predicted_error_m())) > float(
        crlb_m(lawnmower, TARGET, 4.0, 6.0))


def test_predicted_region_covers_the_error_with_dc_estimated(lawnmower: np.ndarray) -> None:
    trials = 300
    ranges = _real_world(lawnmower, TARGET, trials, sigma_db=6.0, decorrelation_m=30.0, key=21)
    fit = fit_channel(lawnmower, ranges, _starts(trials), 0.0, area=AREA, decorrelation_m=None)
    error = (fit.position_enu_m - TARGET)[:, :2]
    assert 0.90 <= inside_95(error, fit.covariance_m2).mean() <= 0.99


def test_decorrelation_estimated_on_a_long_binned_flight() -> None:
    # a 600 x 600 m survey read every metre, binned per 10 m (1,240 bins): the residuals'
    # correlogram gives dc within 20 % of the truth (median over trials)
    survey = SurveyArea(width_m=600, height_m=600, track_spacing_m=30, waypoint_spacing_m=30)
    path = _path(parallel_track_enu_m(survey, 20.0), 1.0)
    target = np.array([290.0, 310.0, 0.0])
    trials = 12
    ranges = _real_world(path, target, trials, sigma_db=6.0, decorrelation_m=30.0, key=5)
    bins = [bin_by_travel(path, row, 10.0) for row in ranges]
    anchors = bins[0].positions_enu_m
    fit = fit_channel(anchors, np.stack([b.ranges_m for b in bins]), _starts(trials), 0.0,
                      spans_m=bins[0].spans_m)
    assert fit.ok.all()
    estimated = fit.decorrelation_m / DC_SAFETY_FACTOR  # the correlogram's own
    assert abs(float(np.median(estimated)) - 30.0) < 6.0


@pytest.mark.parametrize("decorrelation_m", [30.0, None])
def test_predicted_region_covers_the_error_with_binned_readings(
        lawnmower: np.ndarray, decorrelation_m: float | None) -> None:
    # readings every metre binned per 10 m (361 bins): the covariance treats a bin as the
    # shadowing's mean over its 10 m, given dc or estimating it
    trials = 200
    path = _path(lawnmower, 1.0)
    ranges = _real_world(path, TARGET, trials, sigma_db=6.0, decorrelation_m=30.0, key=22)
    bins = [bin_by_travel(path, row, 10.0) for row in ranges]
    np.testing.assert_allclose(np.median(bins[0].spans_m), 10.0)
    fit = fit_channel(bins[0].positions_enu_m, np.stack([b.ranges_m for b in bins]),
                      _starts(trials), 0.0, area=AREA, decorrelation_m=decorrelation_m,
                      spans_m=bins[0].spans_m)
    error = (fit.position_enu_m - TARGET)[:, :2]
    assert 0.90 <= inside_95(error, fit.covariance_m2).mean() <= 0.99


def test_segment_covariance_is_the_double_average_of_the_correlation() -> None:
    # oracle: the mean of exp(-|s - t| / dc) over fine grids of the two segments
    def numeric(h: float, li: float, lj: float, dc: float) -> float:
        s = np.linspace(-li / 2, li / 2, 1201) if li > 0 else np.zeros(1)
        t = h + (np.linspace(-lj / 2, lj / 2, 1201) if lj > 0 else np.zeros(1))
        return float(np.exp(-np.abs(s[:, None] - t[None]) / dc).mean())

    for h, li, lj in ((0.0, 10.0, 10.0), (10.0, 10.0, 10.0), (4.0, 10.0, 6.0),
                      (40.0, 10.0, 3.0), (2.0, 0.0, 10.0), (25.0, 0.0, 0.0)):
        assert segment_covariance(h, li, lj, 30.0) == pytest.approx(
            numeric(h, li, lj, 30.0), rel=2e-3)
    # adjacent 10 m bins correlate 0.81 where points 10 m apart correlate exp(-1/3) = 0.72
    own = segment_covariance(0.0, 10.0, 10.0, 30.0)
    assert segment_covariance(10.0, 10.0, 10.0, 30.0) / own == pytest.approx(0.806,
                                                                                  abs=1e-3)
    assert segment_covariance(10.0, 0.0, 0.0, 30.0) == math.exp(-10.0 / 30.0)


def test_channel_crlb_reduces_to_crlb_m_and_grows_with_correlation(
        lawnmower: np.ndarray) -> None:
    targets = np.array([TARGET, CENTRE, [20.0, 280.0, 0.0]])
    np.testing.assert_allclose(
        channel_crlb_m(lawnmower, targets, 2.0, 4.0, unknown_pl0=False,
                       unknown_exponent=False), crlb_m(lawnmower, targets, 2.0, 4.0))
    np.testing.assert_allclose(
        channel_crlb_m(lawnmower, targets, 2.0, 4.0, unknown_exponent=False),
        crlb_m(lawnmower, targets, 2.0, 4.0, unknown_pl0=True))
    bounds = [channel_crlb_m(lawnmower, targets, 4.0, 6.0, dc) for dc in (0.0, 10.0, 30.0)]
    assert (np.diff(bounds, axis=0) > 0).all()
    # readings every metre carry little more than every 30 m when the shadowing is correlated
    dense = parallel_track_enu_m(SurveyArea(width_m=300, height_m=300, track_spacing_m=30,
                                            waypoint_spacing_m=3), 20.0)
    iid_gain = float(channel_crlb_m(lawnmower, TARGET, 4.0, 6.0) / channel_crlb_m(
        dense, TARGET, 4.0, 6.0))
    corr_gain = float(channel_crlb_m(lawnmower, TARGET, 4.0, 6.0, 30.0) / channel_crlb_m(
        dense, TARGET, 4.0, 6.0, 30.0))
    assert iid_gain > 2.5
    assert corr_gain < 1.3


def test_the_warmed_up_solver_compiles_nothing_more(lawnmower: np.ndarray) -> None:
    warm_up()
    kernels = (kernel.solve_rows, sandwich_rows, kernel.profile_costs, grow_rows)
    compiled = [len(k.signatures) for k in kernels]
    ranges = _world(lawnmower[:30], TARGET, 3, sigma_db=3.0)
    tracker = Tracker(make_strategy("ML-CH"), "DRL", SolverOptions(area=AREA))
    for n in range(1, 31):
        tracker.update(History(lawnmower[:n], ranges[0, :n]))
    batch = Tracker(make_strategy("ML-CH"), "DRL", SolverOptions(), (3,))
    for n in range(1, 31):
        batch.update(History(lawnmower[:n], ranges[:, :n]))
    fit_channel(lawnmower[:30], ranges, _starts(3), 0.0, area=AREA)
    assert [len(k.signatures) for k in kernels] == compiled
