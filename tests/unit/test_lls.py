"""LLS (eqs. 4-8, 10): hand-worked example, oracle agreement, geometry checks, 3D and batches."""

from __future__ import annotations

import numpy as np
import pytest

from companion.localization import NoFix, SolverOptions, locate_set
from tests.unit.conftest import lls_oracle


def test_hand_worked_example() -> None:
    # anchors (0,0), (100,0), (0,100); target (30, 40): ranges 50, sqrt(6500), sqrt(4500).
    # With reference 0: A = 2 [[100, 0], [0, 100]], b = [6000, 8000] -> l = (30, 40).
    anchors = np.array([[0.0, 0, 0], [100, 0, 0], [0, 100, 0]])
    ranges = np.array([50.0, np.sqrt(6500), np.sqrt(4500)])
    fix, residual = locate_set(anchors, ranges, np.array(0), 0.0, SolverOptions())
    assert fix.ok
    np.testing.assert_allclose(fix.position_enu_m, [30, 40, 0], atol=1e-9)
    assert residual == pytest.approx(0.0, abs=1e-12)


@pytest.mark.parametrize("ref", [0, 3, 6])
def test_matches_literal_oracle_with_noise(ref: int) -> None:
    rng = np.random.default_rng(7)
    anchors = np.column_stack([rng.uniform(0, 300, (9, 2)), np.full(9, 25.0)])
    target = np.array([120.0, 210.0, 0.0])
    ranges = np.linalg.norm(anchors - target, axis=1) * rng.uniform(0.8, 1.2, 9)
    fix, _ = locate_set(anchors, ranges, np.array(ref), 0.0, SolverOptions())
    np.testing.assert_allclose(fix.position_enu_m, lls_oracle(anchors, ranges, ref, 0.0),
                               atol=1e-8)


def test_relative_residual_is_eq_10_l1() -> None:
    rng = np.random.default_rng(3)
    anchors = np.column_stack([rng.uniform(0, 300, (5, 2)), np.zeros(5)])
    ranges = np.linalg.norm(anchors[:, :2] - [100, 100], axis=1) + rng.normal(0, 5, 5)
    fix, residual = locate_set(anchors, ranges, np.array(1), 0.0, SolverOptions())
    xy = anchors[:, :2]
    a = 2 * (xy - xy[1])
    b = ranges[1] ** 2 - ranges**2 + (xy**2).sum(1) - (xy[1] ** 2).sum()
    expected = np.abs(b - a @ fix.position_enu_m[:2]).sum() / np.abs(b).sum()
    assert residual == pytest.approx(expected, rel=1e-9)


def test_collinear_set_is_an_explicit_no_fix() -> None:
    anchors = np.array([[0.0, 0, 20], [30, 0, 20], [60, 0, 20], [90, 0, 20]])
    ranges = np.linalg.norm(anchors - [45, 80, 0], axis=1)
    fix, residual = locate_set(anchors, ranges, np.array(0), 0.0, SolverOptions())
    assert fix.no_fix == NoFix.COLLINEAR
    assert not fix.ok
    assert np.isinf(residual)


def test_nearly_collinear_below_spread_threshold_is_no_fix() -> None:
    # GPS-like 0.5 m wobble about a straight track: cross-track is not determined.
    anchors = np.array([[0.0, 0.4, 20], [30, -0.5, 20], [60, 0.3, 20], [90, -0.2, 20]])
    ranges = np.linalg.norm(anchors - [45, 80, 0], axis=1)
    fix, _ = locate_set(anchors, ranges, np.array(0), 0.0, SolverOptions(min_anchor_spread_m=2))
    assert fix.no_fix == NoFix.COLLINEAR


def test_min_norm_keeps_estimate_on_the_anchor_line() -> None:
    anchors = np.array([[0.0, 0, 20], [30, 0, 20], [60, 0, 20]])
    target = np.array([45.0, 0.0, 0.0])  # on the line: along-track is recovered exactly
    ranges = np.linalg.norm(anchors - target, axis=1)
    fix, _ = locate_set(anchors, ranges, np.array(0), 0.0, SolverOptions(degenerate="min_norm"))
    assert fix.ok
    np.testing.assert_allclose(fix.position_enu_m, target, atol=1e-9)
    off_line = np.array([45.0, 80.0, 0.0])  # off the line: the cross-track offset is lost
    ranges = np.linalg.norm(anchors - off_line, axis=1)
    fix, _ = locate_set(anchors, ranges, np.array(0), 0.0, SolverOptions(degenerate="min_norm"))
    np.testing.assert_allclose(fix.position_enu_m, [45, 0, 0], atol=1e-9)


def test_missing_reading_voids_the_set() -> None:
    anchors = np.array([[0.0, 0, 0], [100, 0, 0], [0, 100, 0]])
    fix, _ = locate_set(anchors, np.array([50.0, np.nan, 60.0]), np.array(0), 0.0,
                        SolverOptions())
    assert fix.no_fix == NoFix.MISSING_READING


def test_too_few_anchors() -> None:
    fix, _ = locate_set(np.array([[0.0, 0, 0], [10, 0, 0]]), np.array([5.0, 6.0]),
                        np.array(0), 0.0, SolverOptions())
    assert fix.no_fix == NoFix.TOO_FEW_ANCHORS


def test_horizontal_range_is_clipped_when_range_below_height() -> None:
    # a range shorter than the height difference means "overhead": h = 0, not NaN
    anchors = np.array([[0.0, 0, 50], [100, 0, 50], [0, 100, 50]])
    fix, _ = locate_set(anchors, np.array([10.0, 120.0, 120.0]), np.array(0), 0.0,
                        SolverOptions())
    assert fix.ok
    assert np.isfinite(fix.position_enu_m).all()


def test_3d_solve_when_altitudes_spread() -> None:
    anchors = np.array([[0.0, 0, 10], [300, 0, 60], [300, 300, 20], [0, 300, 90], [150, 150, 40]])
    target = np.array([120.0, 80.0, 5.0])
    ranges = np.linalg.norm(anchors - target, axis=1)
    # the assumed target altitude (0) is wrong: the 3D solve must ignore it and find z = 5
    fix, _ = locate_set(anchors, ranges, np.array(2), 0.0, SolverOptions())
    np.testing.assert_allclose(fix.position_enu_m, target, atol=1e-6)


def test_flat_trajectory_uses_known_target_altitude() -> None:
    anchors = np.array([[0.0, 0, 30], [300, 0, 30], [300, 300, 30], [0, 300, 30]])
    target = np.array([120.0, 80.0, 7.0])
    ranges = np.linalg.norm(anchors - target, axis=1)
    fix, _ = locate_set(anchors, ranges, np.array(0), 7.0, SolverOptions())
    np.testing.assert_allclose(fix.position_enu_m, target, atol=1e-9)


def test_batch_equals_one_by_one() -> None:
    rng = np.random.default_rng(11)
    anchors = np.column_stack([rng.uniform(0, 300, (4, 2)), np.full(4, 20.0)])
    truth = np.linalg.norm(anchors - [150, 100, 0], axis=1)
    ranges = truth * rng.uniform(0.9, 1.1, (6, 5, 4))
    refs = rng.integers(0, 4, (6, 5))
    fix, res = locate_set(anchors, ranges, refs, 0.0, SolverOptions())
    for i in range(6):
        for j in range(5):
            one, one_res = locate_set(anchors, ranges[i, j], refs[i, j], 0.0, SolverOptions())
            np.testing.assert_allclose(fix.position_enu_m[i, j], one.position_enu_m, atol=1e-9)
            assert res[i, j] == pytest.approx(float(one_res), rel=1e-12)


def test_one_low_anchor_does_not_switch_to_a_weak_3d_solve() -> None:
    # an anchor taken during the climb makes z observable on paper only; the horizontal solve
    # with the known target altitude must stay in charge
    anchors = np.array([[0.0, 0, 1.3], [300, 0, 20], [300, 30, 20], [0, 30, 20], [150, 60, 20]])
    target = np.array([120.0, 80.0, 0.0])
    ranges = np.linalg.norm(anchors - target, axis=1) * np.array([1.02, 0.99, 1.01, 0.98, 1.0])
    fix, _ = locate_set(anchors, ranges, np.array(0), 0.0, SolverOptions())
    flat = lls_oracle(anchors, ranges, 0, 0.0)
    np.testing.assert_allclose(fix.position_enu_m, flat, atol=1e-9)
