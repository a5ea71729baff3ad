"""The paper's criteria on synthetic RMSE curves."""

from __future__ import annotations

import math

import numpy as np
import pytest

from companion.localization.metrics import (
    empirical_cdf,
    long_term,
    reliability,
    required_flight_distance_m,
    rmse_m,
)

DIST = np.arange(8) * 30.0


def test_required_distance_is_where_rmse_stays_below_theta() -> None:
    rmse = np.array([90, 40, 15, 25, 18, 12, 10, 9.0])
    # drops below 20 at index 2 but rises again at 3; stays below from index 4
    assert required_flight_distance_m(rmse, DIST, 20.0) == 120.0


def test_required_distance_none_when_last_is_above() -> None:
    assert required_flight_distance_m(np.array([5, 5, 5, 5, 5, 5, 5, 21.0]), DIST, 20) is None


def test_required_distance_nan_counts_as_above() -> None:
    rmse = np.array([np.nan, np.nan, 5, 5, 5, 5, 5, 5])
    assert required_flight_distance_m(rmse, DIST, 20.0) == 60.0
    assert required_flight_distance_m(np.full(8, 3.0), DIST, 20.0) == 0.0


def test_required_distance_honours_localized_mask() -> None:
    rmse = np.full(8, 3.0)
    localized = np.array([0, 0, 0, 1, 1, 1, 1, 1], dtype=bool)
    assert required_flight_distance_m(rmse, DIST, 20.0, localized) == 90.0


def test_reliability_counts_rises_of_at_least_beta() -> None:
    rmse = np.array([50, 40, 41.5, 41.0, 43, 30, 30.5, 29])
    # rises >= 1 m: 40 -> 41.5 and 41 -> 43; 30 -> 30.5 is below beta
    rel = reliability(rmse, beta_m=1.0)
    assert rel.rises == 2
    assert rel.gamma == pytest.approx(0.5)


def test_reliability_of_a_curve_that_never_rises_is_one() -> None:
    rel = reliability(np.array([9.0, 8, 7, 6]), beta_m=1.0)
    assert (rel.gamma, rel.rises) == (1.0, 0)


def test_reliability_ignores_pairs_with_nan() -> None:
    assert reliability(np.array([np.nan, 5.0, 7.0]), 1.0).rises == 1


def test_long_term_mean_and_variance_over_targets() -> None:
    lt = long_term(np.array([10.0, 12.0, 14.0]))
    assert lt.mean_m == pytest.approx(12.0)
    assert lt.var_m2 == pytest.approx(8.0 / 3.0)
    assert math.isnan(long_term(np.array([1.0, np.nan])).mean_m)


def test_rmse_over_trials_with_an_estimate() -> None:
    errors = np.array([3.0, 4.0, np.nan])  # the third trial has no estimate
    sq = np.nansum(errors**2)
    assert rmse_m(sq, 2) == pytest.approx(math.sqrt(12.5))
    assert math.isnan(float(rmse_m(0.0, 0)))


def test_empirical_cdf() -> None:
    x, f = empirical_cdf(np.array([3.0, 1.0, np.nan, 2.0]))
    assert list(x) == [1.0, 2.0, 3.0]
    assert list(f) == pytest.approx([1 / 3, 2 / 3, 1.0])
