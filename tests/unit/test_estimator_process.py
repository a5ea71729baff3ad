"""The estimators' worker process: the same estimates as the localizer in this process, and
one WorkerError when the worker dies."""

from __future__ import annotations

import functools
import os
import signal
from pathlib import Path

import numpy as np
import pytest

from companion.config import load_mission
from companion.errors import WorkerError
from companion.flight.estimator_process import EstimatorProcess
from companion.flight.localizer import LiveLocalizer
from companion.localization import REFERENCES, STRATEGIES
from companion.mission import parallel_track_enu_m

REPO = Path(__file__).resolve().parents[2]


def _make() -> functools.partial[LiveLocalizer]:
    mission = load_mission(REPO / "missions" / "field.yaml")
    channel = mission.radio.channel()
    return functools.partial(LiveLocalizer, tuple(STRATEGIES), REFERENCES, ("ML", "DRL"),
                             mission.solver(), 0.0, channel.exponent,
                             channel.shadowing_sigma_db)


def _anchors(n: int) -> list[tuple[tuple[float, float, float], float]]:
    """The first ``n`` waypoints of a 300 m survey and noisy ranges to (120, 170)."""
    rng = np.random.default_rng(5)
    waypoints = parallel_track_enu_m(load_mission(REPO / "missions" / "field.yaml")
                                     .survey.area(), 30.0)[:n]
    ranges = np.linalg.norm(waypoints - [120.0, 170.0, 0.0], axis=1) * 10 ** (
        rng.normal(0.0, 4.0, n) / 20.0)
    return [(tuple(map(float, w)), float(r)) for w, r in zip(waypoints, ranges, strict=True)]


async def test_the_worker_estimates_as_the_localizer_here() -> None:
    here = _make()()
    async with EstimatorProcess(_make()) as worker:
        for position, range_m in _anchors(30):
            theirs = await worker.add(position, range_m)
            ours = here.add(position, range_m)
    assert [(e.strategy, e.reference) for e in theirs] == [(e.strategy, e.reference)
                                                          for e in ours]
    for a, b in zip(theirs, ours, strict=True):
        np.testing.assert_array_equal(a.step.estimate_enu_m, b.step.estimate_enu_m)
        assert a.radius95_m == b.radius95_m


async def test_a_worker_that_dies_is_one_error() -> None:
    async with EstimatorProcess(_make()) as worker:
        await worker.add((0.0, 0.0, 30.0), 200.0)
        pool = worker._pool
        assert pool is not None
        (pid,) = [p.pid for p in pool._processes.values()]
        os.kill(pid, signal.SIGKILL)
        with pytest.raises(WorkerError, match="the estimators' worker process died"):
            await worker.add((30.0, 0.0, 30.0), 190.0)
