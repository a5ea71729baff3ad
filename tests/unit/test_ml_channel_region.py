"""ML-CH's 95 % region grown beyond the sandwich where the likelihood is not quadratic
(ml_channel.region): unchanged where the cost is quadratic, never inside the sandwich's
ellipse, and covering the error early in a flight, where the sandwich alone does not."""

from __future__ import annotations

import numpy as np
from test_ml_channel import AREA, SURVEY, TARGET, _real_world, _starts, inside_95

from companion.localization.ml_channel import fit_channel
from companion.mission import parallel_track_enu_m


def test_the_region_is_the_sandwich_where_the_cost_is_quadratic() -> None:
    # 0.5 dB of independent shadowing over the whole survey: a 95 % ellipse of about a metre,
    # over which ln d is all but linear in the position
    lawnmower = parallel_track_enu_m(SURVEY, 20.0)
    ranges = _real_world(lawnmower, TARGET, 30, sigma_db=0.5, decorrelation_m=0.0, key=32)
    sandwich, region = (fit_channel(lawnmower, ranges, _starts(30), 0.0, area=AREA,
                                    decorrelation_m=0.0, region=grow) for grow in (False, True))
    assert sandwich.ok.all()
    np.testing.assert_array_equal(region.position_enu_m, sandwich.position_enu_m)
    # the grown fit keeps its sandwich; without growth the two are one
    np.testing.assert_array_equal(region.sandwich_covariance_m2, sandwich.covariance_m2)
    np.testing.assert_array_equal(sandwich.sandwich_covariance_m2, sandwich.covariance_m2)
    scale = np.abs(sandwich.covariance_m2).max(axis=(1, 2))[:, None, None]
    assert (np.abs(region.covariance_m2 - sandwich.covariance_m2) <= 0.03 * scale).all()


def test_the_region_covers_the_error_early_where_the_sandwich_does_not() -> None:
    # the first three tracks flown (33 waypoints, 40 m up), the emitter 140 m beyond the
    # last: 7 dB of shadowing correlated over 30 m
    lawnmower = parallel_track_enu_m(SURVEY, 40.0)
    strip = lawnmower[lawnmower[:, 1] <= 60.0]
    target = np.array([150.0, 200.0, 0.0])
    trials = 200
    ranges = _real_world(strip, target, trials, sigma_db=7.0, decorrelation_m=30.0, key=31)
    sandwich, region = (fit_channel(strip, ranges, _starts(trials), 0.0, area=AREA,
                                    decorrelation_m=30.0, region=grow) for grow in (False, True))
    ok = sandwich.ok
    assert ok.mean() > 0.8
    error = (sandwich.position_enu_m - target)[ok, :2]
    assert inside_95(error, sandwich.covariance_m2[ok]).mean() < 0.75
    assert inside_95(error, region.covariance_m2[ok]).mean() > 0.9
    np.testing.assert_array_equal(region.sandwich_covariance_m2, sandwich.covariance_m2)
    # grown, never shrunk: the region holds the sandwich's ellipse
    grown = region.covariance_m2[ok] - sandwich.covariance_m2[ok]
    trace = np.trace(sandwich.covariance_m2[ok], axis1=1, axis2=2)
    assert (np.linalg.eigvalsh(grown)[:, 0] >= -1e-9 * trace).all()
