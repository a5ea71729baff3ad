"""Chunks of work on a pool of spawned worker processes, merged in order.

A worker that dies (a signal: killed by the kernel for memory, a segfault in compiled code;
or an exit of its own) breaks the whole pool. That is one :class:`~companion.errors.WorkerError`
naming the worker, how it died and the chunk being waited for, never a bare traceback or a
silent exit. Stopped while it waits (a signal turned into an error, Ctrl-C), it ends its
workers at once instead of waiting for their chunks.
"""

from __future__ import annotations

import multiprocessing
import signal
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from multiprocessing.process import BaseProcess
from typing import Any, TypeVar

from companion.errors import WorkerError

T = TypeVar("T")

SIGNAL_HINTS: dict[signal.Signals, str] = {
    signal.SIGKILL: "killed, e.g. by the kernel's out-of-memory killer (see dmesg)",
    signal.SIGSEGV: "a crash in compiled code (rerun with --workers 1 and "
                    "PYTHONFAULTHANDLER=1 to see where)",
    signal.SIGBUS: "a crash in compiled code or a memory-mapped file gone",
    signal.SIGABRT: "aborted by a library",
    signal.SIGTERM: "terminated from outside",
}
"""What each signal that ends a worker usually means."""


def run_chunks(work: Callable[..., T], tasks: Sequence[tuple[Any, ...]], workers: int,
               merge: Callable[[int, T], None],
               on_chunk: Callable[[int, int], None] | None = None) -> None:
    """``merge(i, work(*tasks[i]))`` for every task, in order, on ``workers`` spawned processes
    (in this one for a single worker or task); ``on_chunk(done, total)`` after each. A worker
    that dies raises :class:`~companion.errors.WorkerError`."""
    if workers <= 1 or len(tasks) == 1:
        for i, task in enumerate(tasks):
            merge(i, work(*task))
            if on_chunk:
                on_chunk(i + 1, len(tasks))
        return
    context = multiprocessing.get_context("spawn")
    before = set(multiprocessing.active_children())
    broken_at = None
    with ProcessPoolExecutor(max_workers=workers, mp_context=context) as pool:
        futures = [pool.submit(work, *task) for task in tasks]
        # the pool starts its workers as the tasks are submitted
        started = [p for p in multiprocessing.active_children() if p not in before]
        try:
            for i, future in enumerate(futures):
                try:
                    result = future.result()
                except BrokenProcessPool:
                    broken_at = i
                    break
                merge(i, result)
                if on_chunk:
                    on_chunk(i + 1, len(tasks))
        except BaseException:
            # stopped (a signal's error, Ctrl-C): end the workers rather than wait for their chunks
            for process in started:
                process.terminate()
            raise
    if broken_at is not None:  # the pool has joined every worker: their exit codes are known
        raise WorkerError(f"{death(started)}, while chunk {broken_at + 1} of {len(tasks)} "
                          f"was awaited; nothing was written")


def death(workers: Sequence[BaseProcess]) -> str:
    """How the first worker to die of ``workers`` (joined processes) died, as a phrase: the
    pool ends the others with SIGTERM, so a worker that died otherwise is named first."""
    ended = [(p.pid, p.exitcode) for p in workers if p.exitcode]
    if not ended:
        return "a worker process died"
    pid, code = next((e for e in ended if e[1] != -signal.SIGTERM), ended[0])
    if code > 0:
        return f"worker process {pid} exited with code {code}"
    try:
        name = signal.Signals(-code)
    except ValueError:
        return f"worker process {pid} died of signal {-code} (exit code {code})"
    hint = SIGNAL_HINTS.get(name)
    return f"worker process {pid} died of {name.name} (exit code {code}" + (
        f": {hint})" if hint else ")")
