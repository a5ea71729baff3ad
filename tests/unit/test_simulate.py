"""The Monte Carlo batch: seeded reproducibility, independence from chunking and workers, and
agreement with a live-style one-trial-at-a-time replay of the same draws."""

from __future__ import annotations

import numpy as np
import pytest

from companion.config import parse_mission
from companion.localization import History, SolverOptions, Tracker, make_strategy
from companion.simulate.job import experiments
from companion.simulate.monte_carlo import (
    draw_ranges_m,
    simulate,
    simulation_workers,
    target_chunks,
)

MISSION = parse_mission({
    "origin": {"lat_deg": 35.7, "lon_deg": -78.7},
    "radio": {"shadowing_sigma_db": 1.0},
    "simulation": {"trials": 12, "grid": 3, "targets": "grid", "seed": 4},
})
STRATEGIES = ("CON", "CUM", "CHLM", "CLS")


def _run(workers: int = 1, seed: int = 4):
    spec = experiments(MISSION, STRATEGIES)["grid"]
    spec = type(spec)(**{**spec.__dict__, "seed": seed})
    return simulate(spec, workers)


def test_fixed_seed_reproduces_exactly() -> None:
    a, b = _run(), _run()
    for key in a.curves:
        np.testing.assert_array_equal(a.curves[key].rmse_m, b.curves[key].rmse_m)


def test_other_seed_differs() -> None:
    a, c = _run(seed=4), _run(seed=5)
    assert not np.array_equal(a.curves[("CUM", "DRL")].rmse_m, c.curves[("CUM", "DRL")].rmse_m)


def test_two_workers_give_identical_results() -> None:
    a, b = _run(workers=1), _run(workers=2)
    for key in a.curves:
        np.testing.assert_array_equal(a.curves[key].rmse_m, b.curves[key].rmse_m)


@pytest.mark.parametrize("name", STRATEGIES)
def test_batch_equals_trial_by_trial_replay(name: str) -> None:
    spec = experiments(MISSION, (name,), ("DRL",))["grid"]
    result = simulate(spec)
    target = 4
    ranges = draw_ranges_m(spec, target)
    truth = spec.targets_enu_m[target]
    sq = np.zeros(len(spec.waypoints_enu_m))
    for trial in range(spec.trials):
        tracker = Tracker(make_strategy(name), "DRL", SolverOptions(), (), truth[2])
        for n in range(1, len(spec.waypoints_enu_m) + 1):
            step = tracker.update(History(spec.waypoints_enu_m[:n], ranges[trial, :n]))
            if not np.isnan(step.estimate_enu_m).any():
                sq[n - 1] += np.sum((step.estimate_enu_m - truth) ** 2)
    expected = np.sqrt(sq / spec.trials)
    got = result.curves[(name, "DRL")].rmse_m[target]
    covered = result.curves[(name, "DRL")].coverage[target] == 1.0
    np.testing.assert_allclose(got[covered], expected[covered], rtol=1e-9)


def test_a_strategy_the_reference_cannot_change_is_tracked_once() -> None:
    spec = experiments(MISSION, ("CON", "CUM", "CLS", "ML"))["grid"]
    assert spec.tracked_keys == [("CON", "SRL"), ("CUM", "SRL"), ("CUM", "DRL"), ("CLS", "SRL"),
                                 ("ML", "SRL")]
    result = simulate(spec)
    for name in ("CON", "CLS", "ML"):
        srl, drl = result.curves[(name, "SRL")], result.curves[(name, "DRL")]
        np.testing.assert_array_equal(srl.rmse_m, drl.rmse_m)


@pytest.mark.parametrize(("trials", "workers", "sizes"), [
    (5, 2, [61, 60]),  # few trials: one chunk a worker, not 16 chunks of 8
    (200, 2, [8] * 15 + [1]),  # the old chunks of 8 targets
    (1000, 1, [8] * 15 + [1]),
    (0, 1, [8] * 15 + [1]),  # trials unknown: chunks of 8
])
def test_chunks_hold_every_target_once_sized_by_their_rows(trials: int, workers: int,
                                                            sizes: list[int]) -> None:
    chunks = target_chunks(121, trials, workers)
    assert [len(c) for c in chunks] == sizes
    assert [t for c in chunks for t in c] == list(range(121))


def test_a_small_run_stays_in_one_process() -> None:
    few = experiments(MISSION, STRATEGIES)  # 9 targets x 12 trials
    assert simulation_workers(few, 2) == 1
    many = {k: type(s)(**{**s.__dict__, "trials": 400}) for k, s in few.items()}
    assert simulation_workers(many, 2) == 2
