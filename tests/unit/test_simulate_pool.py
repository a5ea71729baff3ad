"""The chunk pool of ``companion simulate``: a worker process killed by a real signal mid-run is
one ``WorkerError`` line naming the worker and the signal, from the library and from the CLI; a
run stopped by SIGTERM (a time limit) is one ``TerminatedError`` line and ends its workers."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import psutil
import pytest

from companion.errors import TerminatedError, WorkerError
from companion.simulate.pool import run_chunks

ROOT = Path(__file__).resolve().parents[2]


def _chunk(i: int, doomed: int, signum: int) -> int:
    """Task ``i``: the worker running task ``doomed`` sends itself ``signum``."""
    if i == doomed:
        os.kill(os.getpid(), signum)
        time.sleep(10.0)  # the signal ends the process before this returns
    return i * i


@pytest.mark.parametrize(("signum", "name"), [(signal.SIGKILL, "SIGKILL"),
                                              (signal.SIGSEGV, "SIGSEGV")])
def test_a_worker_killed_by_a_signal_is_one_line_naming_it(signum: int, name: str) -> None:
    merged: list[tuple[int, int]] = []
    tasks = [(i, 2, int(signum)) for i in range(4)]
    with pytest.raises(WorkerError) as caught:
        run_chunks(_chunk, tasks, 2, lambda i, r: merged.append((i, r)))
    message = str(caught.value)
    assert "\n" not in message
    assert f"died of {name} (exit code {-int(signum)}" in message
    assert "of 4 was awaited" in message
    assert merged == [(i, i * i) for i in range(len(merged))]
    assert len(merged) <= 2


def test_a_healthy_pool_merges_every_chunk_in_order() -> None:
    merged: list[tuple[int, int]] = []
    run_chunks(_chunk, [(i, -1, 0) for i in range(5)], 2, lambda i, r: merged.append((i, r)))
    assert merged == [(i, i * i) for i in range(5)]


def _start_simulate(tmp_path: Path) -> tuple[subprocess.Popen[str], list[psutil.Process]]:
    """A real ``companion simulate`` on two workers (a run of minutes), in its own process
    group as ``timeout`` runs a command, once both workers are up."""
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    run = subprocess.Popen(
        [sys.executable, "-m", "companion.cli", "simulate", str(ROOT / "missions/paper.yaml"),
         "--strategies", "ML-CH", "--references", "DRL", "--trials", "200", "--grid", "5",
         "--no-figures", "--workers", "2", "--out", str(tmp_path / "out")],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env, cwd=tmp_path,
        start_new_session=True)
    parent = psutil.Process(run.pid)
    deadline = time.monotonic() + 60.0
    workers: list[psutil.Process] = []
    while len(workers) < 2 and time.monotonic() < deadline and run.poll() is None:
        workers = [p for p in parent.children()
                   if "multiprocessing.spawn" in " ".join(p.cmdline())]
        time.sleep(0.2)
    if len(workers) < 2:
        run.kill()
        run.communicate()
        pytest.fail("the run did not start two workers")
    return run, workers


def _finish(run: subprocess.Popen[str]) -> str:
    """The run's stderr once it has ended (killed if it outlasts 120 s)."""
    try:
        return run.communicate(timeout=120.0)[1]
    finally:
        if run.poll() is None:
            run.kill()
            run.communicate()


def test_companion_simulate_with_a_worker_killed_mid_run_prints_one_error_line(
        tmp_path: Path) -> None:
    run, workers = _start_simulate(tmp_path)
    workers[0].send_signal(signal.SIGKILL)
    stderr = _finish(run)
    assert run.returncode == WorkerError.exit_code
    assert stderr.startswith(f"WorkerError: worker process {workers[0].pid} died of SIGKILL "
                             "(exit code -9")
    assert stderr.count("\n") == 1
    assert not (tmp_path / "out" / "summary.csv").exists()


@pytest.mark.parametrize("group", [True, False], ids=["process-group", "main-only"])
def test_companion_simulate_stopped_by_sigterm_says_so_in_one_line(tmp_path: Path,
                                                                   group: bool) -> None:
    """SIGTERM to the run's process group (what ``timeout`` sends) or to the main process
    only: one ``TerminatedError`` line and exit 143 at once, the workers ended (the leaked
    semaphore warning alone was what such a stop printed before)."""
    run, workers = _start_simulate(tmp_path)
    sent_s = time.monotonic()
    if group:
        os.killpg(run.pid, signal.SIGTERM)
    else:
        run.send_signal(signal.SIGTERM)
    stderr = _finish(run)
    assert time.monotonic() - sent_s < 30.0
    assert run.returncode == TerminatedError.exit_code
    assert stderr.startswith("TerminatedError: companion simulate was stopped by SIGTERM after ")
    assert stderr.count("\n") == 1
    assert not any(w.is_running() and w.status() != psutil.STATUS_ZOMBIE for w in workers)
