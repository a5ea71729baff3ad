"""Strategies: one contract test over the whole registry, and each index set against the
paper's formulas (Section III)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from companion.localization import (
    REFERENCES,
    STRATEGIES,
    History,
    NoFix,
    SolverOptions,
    Tracker,
    make_strategy,
)
from companion.localization.strategies import Strategy, fml_indices, register
from tests.unit.conftest import lls_oracle

OFF_LINE_TARGET = np.array([137.0, 101.0, 0.0])


def _fly(name: str, reference: str, waypoints: np.ndarray, ranges: np.ndarray,
         options: SolverOptions | None = None) -> list:
    tracker = Tracker(make_strategy(name), reference, options or SolverOptions())
    return [tracker.update(History(waypoints[:n], ranges[..., :n]))
            for n in range(1, len(waypoints) + 1)]


@pytest.mark.parametrize("reference", REFERENCES)
@pytest.mark.parametrize("name", list(STRATEGIES))
def test_noise_free_recovery_once_geometry_allows(name: str, reference: str,
                                                  lawnmower: np.ndarray) -> None:
    ranges = np.linalg.norm(lawnmower - OFF_LINE_TARGET, axis=1)
    steps = _fly(name, reference, lawnmower, ranges)
    fixes = [s for s in steps if s.fix.ok]
    assert fixes, f"{name} never had a fix"
    for s in fixes:
        np.testing.assert_allclose(s.fix.position_enu_m, OFF_LINE_TARGET, atol=1e-6)
    # every step either has a fix or says why not; an estimate is never inf
    for s in steps:
        assert s.fix.ok or int(s.fix.no_fix) in {int(r) for r in NoFix if r != NoFix.FIX}
        assert not np.isinf(s.estimate_enu_m).any()


@pytest.mark.parametrize("name", list(STRATEGIES))
def test_first_survey_row_never_fixes(name: str, lawnmower: np.ndarray) -> None:
    ranges = np.linalg.norm(lawnmower - OFF_LINE_TARGET, axis=1)
    steps = _fly(name, "DRL", lawnmower[:11], ranges[:11])
    assert all(not s.fix.ok for s in steps)
    assert all(np.isnan(s.estimate_enu_m).all() for s in steps)
    reasons = {int(s.fix.no_fix) for s in steps[2:]}
    assert NoFix.COLLINEAR in reasons
    assert reasons <= {NoFix.COLLINEAR, NoFix.TOO_FEW_ANCHORS}


def test_registry_rejects_duplicate_names() -> None:
    with pytest.raises(ValueError, match="registered twice"):
        @register
        class Again(Strategy):
            name = "CUM"

            def select(self, history, solve):  # type: ignore[no-untyped-def]
                return None


@pytest.mark.parametrize("n", [3, 4, 7, 12, 60, 121])
def test_fml_index_set(n: int) -> None:
    # {1, round((N + 1) / 2), N}, MATLAB round (half away from zero), 1-based
    expected_mid = math.floor((n + 1) / 2 + 0.5)
    assert list(fml_indices(n) + 1) == [1, expected_mid, n]


@pytest.mark.parametrize("n", [5, 13, 30, 121])
def test_fmlm_argmax(n: int, lawnmower: np.ndarray) -> None:
    ranges = np.linalg.norm(lawnmower - OFF_LINE_TARGET, axis=1)
    last = _fly("FMLM", "SRL", lawnmower[:n], ranges[:n])[-1]
    p = lawnmower[:n]
    score = [np.linalg.norm(p[0] - p[m]) + np.linalg.norm(p[m] - p[n - 1])
             for m in range(1, n - 1)]
    assert list(last.selection.indices) == [0, 1 + int(np.argmax(score)), n - 1]


@pytest.mark.parametrize(
    ("n", "expected"),
    [
        (11, None),  # first row: collinear -> FML
        (12, [0, 10, 11]),  # triangle
        (15, [0, 10, 11, 14]),  # four vertices
        (27, [0, 10, 11, 22, 26]),  # two rows + a partial third: five vertices
        (121, [0, 10, 110, 120]),
    ],
)
def test_chlm_hull_on_lawnmower_prefixes(n: int, expected: list[int] | None,
                                          lawnmower: np.ndarray) -> None:
    ranges = np.linalg.norm(lawnmower - OFF_LINE_TARGET, axis=1)
    last = _fly("CHLM", "SRL", lawnmower[:n], ranges[:n])[-1]
    got = list(last.selection.indices)
    assert got == (list(fml_indices(n)) if expected is None else expected)


def test_chlm_more_than_five_vertices_drops_least_area() -> None:
    # a regular hexagon plus its centre: six hull vertices; dropping any one loses the same
    # area, so the first (in hull order) goes; five remain
    angles = np.deg2rad(np.arange(0, 360, 60))
    ring = np.column_stack([100 * np.cos(angles), 100 * np.sin(angles), np.full(6, 20.0)])
    ring[3, :2] *= 1.2  # make vertex 3 the most important one
    ranges = np.linalg.norm(ring - [10.0, 5.0, 0.0], axis=1)
    last = _fly("CHLM", "SRL", ring, ranges)[-1]
    assert len(last.selection.indices) == 5
    assert 3 in last.selection.indices


def test_cls_picks_three_smallest_measured_ranges(lawnmower: np.ndarray) -> None:
    rng = np.random.default_rng(5)
    ranges = np.linalg.norm(lawnmower - OFF_LINE_TARGET, axis=1) * rng.uniform(0.9, 1.1, 121)
    steps = _fly("CLS", "DRL", lawnmower, ranges)
    for n in (3, 40, 121):
        expected = sorted(np.argsort(ranges[:n], kind="stable")[:3])
        assert sorted(steps[n - 1].selection.indices) == expected


def test_con_switch_follows_relative_residual(lawnmower: np.ndarray) -> None:
    # min_norm makes collinear sets solvable with a nonzero residual, so both candidates exist
    rng = np.random.default_rng(2)
    ranges = np.linalg.norm(lawnmower - OFF_LINE_TARGET, axis=1) * rng.uniform(0.9, 1.1, 121)
    options = SolverOptions(degenerate="min_norm")
    steps = _fly("CON", "SRL", lawnmower, ranges, options)
    from companion.localization import locate_set

    switched = 0
    for n in range(4, 122):
        newer, older = np.array([n - 3, n - 2, n - 1]), np.array([n - 4, n - 3, n - 2])
        _, r_new = locate_set(lawnmower[newer], ranges[newer], np.array(0), 0.0, options)
        _, r_old = locate_set(lawnmower[older], ranges[older], np.array(0), 0.0, options)
        expected = newer if r_new <= r_old + 1e-12 else older
        assert list(steps[n - 1].selection.indices) == list(expected)
        switched += int(r_new > r_old + 1e-12)
    assert switched > 0  # the switch really happened on this flight


def test_cum_incremental_equals_batch_lstsq(lawnmower: np.ndarray) -> None:
    rng = np.random.default_rng(9)
    ranges = np.linalg.norm(lawnmower - OFF_LINE_TARGET, axis=1) * rng.uniform(0.8, 1.2, 121)
    for reference in REFERENCES:
        steps = _fly("CUM", reference, lawnmower, ranges)
        for n in (12, 30, 77, 121):
            ref = 0 if reference == "SRL" else int(np.argmin(ranges[:n]))
            oracle = lls_oracle(lawnmower[:n], ranges[:n], ref, 0.0)
            np.testing.assert_allclose(steps[n - 1].fix.position_enu_m, oracle, atol=1e-9)


def test_estimate_is_held_through_a_no_fix(lawnmower: np.ndarray) -> None:
    ranges = np.linalg.norm(lawnmower - OFF_LINE_TARGET, axis=1)
    steps = _fly("CON", "SRL", lawnmower, ranges)
    held = [s for s in steps[12:] if not s.fix.ok]
    assert held
    assert all(s.held for s in held)
    for s in held:
        np.testing.assert_allclose(s.estimate_enu_m, OFF_LINE_TARGET, atol=1e-6)


def test_tracker_rejects_out_of_order_updates(lawnmower: np.ndarray) -> None:
    tracker = Tracker(make_strategy("CUM"), "DRL", SolverOptions())
    with pytest.raises(ValueError, match="expects anchor 0"):
        tracker.update(History(lawnmower[:2], np.ones(2)))
