"""The CRLB against a Monte Carlo of the maximum-likelihood-like limit: an oracle check of the
Fisher information by finite differences of the log-likelihood."""

from __future__ import annotations

import math

import numpy as np
import pytest

from companion.localization.bounds import horizontal_crlb_m


def _fisher_numeric(anchors: np.ndarray, target: np.ndarray, alpha: float, sigma: float):
    """E[grad log p grad log p^T] for Gaussian dB residuals, by central differences of the mean
    RSSI (an independent formulation of the same information)."""
    def mean_rssi(xy: np.ndarray) -> np.ndarray:
        p = np.array([xy[0], xy[1], target[2]])
        return -10 * alpha * np.log10(np.linalg.norm(anchors - p, axis=1))

    h = 1e-4
    jac = np.stack([(mean_rssi(target[:2] + h * e) - mean_rssi(target[:2] - h * e)) / (2 * h)
                    for e in np.eye(2)], axis=1)
    return jac.T @ jac / sigma**2


def test_matches_numeric_fisher_information() -> None:
    rng = np.random.default_rng(1)
    anchors = np.column_stack([rng.uniform(0, 300, (12, 2)), np.full(12, 20.0)])
    target = np.array([140.0, 90.0, 0.0])
    fisher = _fisher_numeric(anchors, target, 2.0, 4.0)
    expected = math.sqrt(np.trace(np.linalg.inv(fisher)))
    assert horizontal_crlb_m(anchors, target, 2.0, 4.0) == pytest.approx(expected, rel=1e-6)


def test_collinear_anchors_give_an_infinite_bound_and_no_noise_zero() -> None:
    anchors = np.array([[0.0, 0, 20], [30, 0, 20], [60, 0, 20]])
    assert math.isinf(horizontal_crlb_m(anchors, np.array([30.0, 0.0, 0.0]), 2.0, 4.0))
    assert horizontal_crlb_m(anchors, np.array([30.0, 50.0, 0.0]), 2.0, 0.0) == 0.0


def test_prefix_bounds_match_the_per_set_bound() -> None:
    from companion.localization.bounds import prefix_crlb_m
    from companion.mission import SurveyArea, parallel_track_enu_m

    wp = parallel_track_enu_m(SurveyArea(width_m=300, height_m=300, track_spacing_m=30,
                                         waypoint_spacing_m=30), 20.0)
    targets = np.array([[150.0, 150.0, 0.0], [37.0, 201.0, 0.0]])
    bounds = prefix_crlb_m(wp, targets, 2.0, 4.0)
    assert bounds.shape == (2, 121)
    for t, target in enumerate(targets):
        for n in (12, 40, 121):
            assert bounds[t, n - 1] == pytest.approx(horizontal_crlb_m(wp[:n], target, 2.0, 4.0),
                                                     rel=1e-9)
    assert np.all(np.diff(bounds[:, 11:], axis=1) <= 1e-9)  # more anchors never hurt


def _symmetric(radius: float, height: float) -> np.ndarray:
    """Four anchors on a circle of ``radius`` at ``height`` above a target at the origin."""
    return np.array([[radius, 0, height], [-radius, 0, height], [0, radius, height],
                     [0, -radius, height]])


def test_symmetric_anchors_match_the_closed_form_in_2d_and_3d() -> None:
    from companion.localization.bounds import crlb_m

    radius, height, alpha, sigma = 40.0, 30.0, 2.0, 4.0
    k = 10 * alpha / (sigma * math.log(10))
    d2 = radius**2 + height**2
    anchors, origin = _symmetric(radius, height), np.zeros(3)
    # F = k^2 (2 R^2 / d^4) I horizontally, k^2 4 h^2 / d^4 vertically
    assert float(crlb_m(anchors, origin, alpha, sigma)) == pytest.approx(d2 / (k * radius))
    expected_3d = math.sqrt(d2**2 / (k * radius) ** 2 + d2**2 / (4 * (k * height) ** 2))
    assert float(crlb_m(anchors, origin, alpha, sigma, dims=3)) == pytest.approx(expected_3d)


def test_unknown_transmit_power_costs_nothing_when_balanced_and_more_otherwise() -> None:
    from companion.localization.bounds import crlb_m

    anchors, origin = _symmetric(40.0, 30.0), np.zeros(3)
    known = float(crlb_m(anchors, origin, 2.0, 4.0))
    # the horizontal derivatives sum to zero around a centred target: PL0 is separable
    assert float(crlb_m(anchors, origin, 2.0, 4.0, unknown_pl0=True)) == pytest.approx(known)
    # anchors at one altitude cannot tell a lower target from a weaker transmitter
    assert math.isinf(float(crlb_m(anchors, origin, 2.0, 4.0, dims=3, unknown_pl0=True)))
    off_centre = np.array([25.0, -10.0, 0.0])
    assert float(crlb_m(anchors, off_centre, 2.0, 4.0, unknown_pl0=True)) > float(
        crlb_m(anchors, off_centre, 2.0, 4.0)) * 1.01


def test_batched_bound_with_weights_leaves_anchors_out() -> None:
    from companion.localization.bounds import crlb_m

    rng = np.random.default_rng(3)
    anchors = np.column_stack([rng.uniform(0, 300, (2, 9, 2)).reshape(18, 2),
                               np.full(18, 20.0)]).reshape(2, 9, 3)
    targets = np.array([[100.0, 50.0, 0.0], [200.0, 250.0, 0.0]])
    weights = np.ones((2, 9))
    weights[1, 6:] = 0
    batched = crlb_m(anchors, targets, 2.0, 4.0, weights=weights)
    assert batched[0] == pytest.approx(horizontal_crlb_m(anchors[0], targets[0], 2.0, 4.0))
    assert batched[1] == pytest.approx(horizontal_crlb_m(anchors[1, :6], targets[1], 2.0, 4.0))
