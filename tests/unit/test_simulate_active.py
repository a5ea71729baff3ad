"""``simulate --search active``: the active search's Monte Carlo against the fixed lawnmower on
the same noise, its fallback, its distances and its CLI."""

from __future__ import annotations

import csv
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from companion.config import Mission, load_mission, with_overrides
from companion.simulate.active import simulate_active
from companion.simulate.job import active_setup, experiments
from companion.simulate.monte_carlo import simulate

REPO = Path(__file__).resolve().parents[2]


def _mission(**overrides: object) -> Mission:
    base = {"simulation.trials": 12, "simulation.grid": 2, "simulation.targets": "grid",
            "radio.shadowing_sigma_db": 2.0, "flight.altitude_m": 30.0, "search.mode": "active",
            "search.leg_points": 7}
    base.update(overrides)
    return with_overrides(load_mission(REPO / "missions/paper.yaml"), base)


def test_lawnmower_reference_is_the_fixed_pattern_simulation_on_the_same_noise() -> None:
    mission = _mission()
    spec = experiments(mission, ("ML",), ("DRL",))["grid"]
    active = simulate_active(spec, active_setup(mission, "ML"))
    fixed = simulate(spec).curves[("ML", "DRL")]
    # the fixed-pattern RMSE at the last waypoint, per target, from its own sums
    np.testing.assert_allclose(active.lawnmower_rmse_m, fixed.rmse_m[:, -1], rtol=1e-9)


def test_active_search_replans_and_flies_less_than_the_lawnmower() -> None:
    mission = _mission()
    spec = experiments(mission, ("ML",), ("DRL",))["grid"]
    result = simulate_active(spec, active_setup(mission, "ML"))
    assert result.replanned.min() == 1.0
    assert (result.distance_m < result.lawnmower_distance_m).all()
    assert np.isfinite(result.flown_crlb_m).all()
    # two legs of 7 around a 2 dB estimate: a few metres, the CRLB of what was flown nearby
    assert (result.final_rmse_m < 3 * result.flown_crlb_m).all()


@pytest.mark.parametrize("path", ["missions/paper.yaml", "missions/field.yaml"])
def test_active_search_beats_the_lawnmower_at_equal_noise(path: str) -> None:
    # the mission's own search settings and noise (0.1 dB, and 4 dB at 30 m), one grid of
    # targets, the same readings on the lawnmower part: better final accuracy in less flight
    mission = with_overrides(load_mission(REPO / path), {
        "simulation.trials": 30, "simulation.grid": 3, "simulation.targets": "grid",
        "search.mode": "active", "localization.strategy": "ML"})
    spec = experiments(mission, ("ML",), ("DRL",))["grid"]
    result = simulate_active(spec, active_setup(mission, "ML"))
    assert result.final_rmse_m.mean() < 0.9 * result.lawnmower_rmse_m.mean()
    assert result.distance_m.mean() < 0.6 * result.lawnmower_distance_m
    assert (result.final_rmse_m < result.lawnmower_rmse_m).mean() >= 0.8


def test_an_estimate_leaving_the_pattern_falls_back_to_the_rest_of_the_survey() -> None:
    # re-plan at the first fix (a poor one, 6 dB) with tight legs: many estimates move out
    mission = _mission(**{"radio.shadowing_sigma_db": 6.0, "search.trigger_error_m": 500.0,
                          "search.max_half_leg_m": 20.0, "search.fallback_factor": 1.0})
    spec = experiments(mission, ("ML",), ("DRL",))["grid"]
    result = simulate_active(spec, active_setup(mission, "ML"))
    assert result.fell_back.mean() > 0.2
    # a trial that fell back flew a detour and then the whole rest of the survey
    everyone = result.fell_back == 1.0
    assert (result.distance_m[everyone] > result.lawnmower_distance_m).all()


def test_results_do_not_depend_on_the_worker_count() -> None:
    mission = _mission(**{"simulation.grid": 3, "simulation.trials": 6})
    spec = experiments(mission, ("ML",), ("DRL",))["grid"]
    setup = active_setup(mission, "ML")
    one, two = simulate_active(spec, setup, 1), simulate_active(spec, setup, 2)
    for a, b in zip((one.final_rmse_m, one.distance_m), (two.final_rmse_m, two.distance_m),
                    strict=True):
        np.testing.assert_array_equal(a, b)


def test_cli_writes_the_active_table_and_csv(tmp_path: Path) -> None:
    out = tmp_path / "out"
    r = subprocess.run([sys.executable, "-m", "companion.cli", "simulate", "missions/paper.yaml",
                        "--trials", "4", "--grid", "2", "--targets", "grid", "--strategies",
                        "ML", "--search", "active", "--primary", "ML", "--workers", "1",
                        "--no-figures", "--out", str(out)],
                       cwd=REPO, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert "active search: primary ML" in r.stdout
    with (out / "active_search.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 4
    assert {float(row["replanned"]) for row in rows} <= {0.0, 0.25, 0.5, 0.75, 1.0}
    assert all(float(row["flight_distance_m"]) > 0 for row in rows)


@pytest.mark.parametrize("primary", ["CUM", "HYBRID"])
def test_cli_refuses_a_primary_without_per_trial_estimates(tmp_path: Path, primary: str) -> None:
    r = subprocess.run([sys.executable, "-m", "companion.cli", "simulate", "missions/paper.yaml",
                        "--trials", "2", "--grid", "2", "--search", "active", "--primary",
                        primary, "--out", str(tmp_path)],
                       cwd=REPO, capture_output=True, text=True, timeout=300)
    assert r.returncode == 2
    assert r.stderr.count("\n") == 1
    assert "--primary" in r.stderr
    assert "Traceback" not in r.stderr

