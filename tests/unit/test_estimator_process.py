"""The estimators' worker process: the same estimates as the localizer in this process, and
one WorkerError when the worker dies."""

from __future__ import annotations

import functools
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from companion.config import load_mission
from companion.errors import WorkerError
from companion.flight.estimator_process import PARENT_POLL_S, EstimatorProcess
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


_FLIGHT = """
import asyncio, functools, sys
sys.path.insert(0, {tests!r})
from test_estimator_process import _make
from companion.flight.estimator_process import PARENT_POLL_S, EstimatorProcess

async def main():
    async with EstimatorProcess(_make()) as worker:
        await worker.add((0.0, 0.0, 30.0), 200.0)
        (pid,) = [p.pid for p in worker._pool._processes.values()]
        print(pid, flush=True)
        await asyncio.sleep(60)

asyncio.run(main())
"""


def _alive(pid: int) -> bool:
    """Whether ``pid`` runs (a zombie, dead but not yet reaped by init, counts as gone)."""
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except FileNotFoundError:
        return False
    return state != "Z"


def test_the_worker_exits_when_its_flight_process_is_killed() -> None:
    with subprocess.Popen(
            [sys.executable, "-c", _FLIGHT.format(tests=str(Path(__file__).parent))],
            stdout=subprocess.PIPE, text=True, cwd=REPO) as flight:
        assert flight.stdout is not None
        worker = int(flight.stdout.readline())
        assert _alive(worker)
        flight.kill()  # SIGKILL: no __aexit__, no atexit
        flight.wait(10)
    deadline = time.monotonic() + 10 * PARENT_POLL_S
    while _alive(worker) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not _alive(worker), "the worker outlived its flight process"
