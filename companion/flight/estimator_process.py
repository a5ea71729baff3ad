"""The live estimators in a worker process of their own.

MAVSDK calls Python back on its own thread, once per subscription per message, and each call
must take the GIL; when it cannot fast enough, MAVSDK drops telemetry. Estimators running on a
thread of the flight's process compete for that GIL (12 strategies x 2 references after every
measurement; at a simulator's speed-up PX4's streams bring hundreds of callbacks a second), so
they run in a spawned process holding the flight's
:class:`~companion.flight.localizer.LiveLocalizer`: the flight's process keeps only the
telemetry, the radio and the log, and on two cores each side has one. A measurement goes over
as its position and range, the estimates come back pickled (about 8 kB, under a millisecond).

The worker ignores SIGINT, as it was started with it ignored: Ctrl-C at the terminal reaches
the whole process group, and the flight, not the worker, decides how to stop (the worker ends
with it). A worker that dies is one :class:`~companion.errors.WorkerError`; a worker whose
flight process died (SIGKILL, the out-of-memory killer) exits within ``PARENT_POLL_S``, as it
would otherwise live on holding its memory (its call queue never closes: it holds both ends).
"""

from __future__ import annotations

import asyncio
import multiprocessing
import os
import signal
import threading
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from types import TracebackType

from companion.errors import WorkerError
from companion.flight.localizer import LiveEstimate, LiveLocalizer
from companion.localization import warmup

PARENT_POLL_S = 1.0
"""How often the worker checks that the flight process that started it is alive, seconds."""

_localizer: LiveLocalizer | None = None
"""The worker's localizer (set by :func:`_start` in the worker process only)."""


def _start(make: Callable[[], LiveLocalizer]) -> None:
    """In the worker: the watch on the flight process, the localizer, and every compiled
    solver loaded before the first measurement."""
    global _localizer
    parent = os.getppid()
    threading.Thread(target=_exit_with_parent, args=(parent,), daemon=True,
                     name="parent-watch").start()
    warmup.warm_up()
    _localizer = make()


def _exit_with_parent(parent: int) -> None:
    """Exit this worker once ``parent`` is no longer its parent (it died; the worker was
    re-parented)."""
    while os.getppid() == parent:
        time.sleep(PARENT_POLL_S)
    os._exit(0)


def _ready() -> bool:
    return _localizer is not None


def _add(position_enu_m: tuple[float, float, float], range_m: float) -> list[LiveEstimate]:
    assert _localizer is not None
    return _localizer.add(position_enu_m, range_m)


class EstimatorProcess:
    """``async with EstimatorProcess(make) as estimators:`` a worker process holding the
    localizer ``make()`` builds (``make`` must pickle: a ``functools.partial`` of
    LiveLocalizer); ``await estimators.add(position_enu_m, range_m)`` as
    :meth:`LiveLocalizer.add`."""

    def __init__(self, make: Callable[[], LiveLocalizer]) -> None:
        self._make = make
        self._pool: ProcessPoolExecutor | None = None

    async def __aenter__(self) -> EstimatorProcess:
        context = multiprocessing.get_context("spawn")
        main = threading.current_thread() is threading.main_thread()
        before = signal.signal(signal.SIGINT, signal.SIG_IGN) if main else None
        try:  # the worker is spawned (at the first submit) with SIGINT ignored, and keeps it so
            self._pool = ProcessPoolExecutor(max_workers=1, mp_context=context,
                                             initializer=_start, initargs=(self._make,))
            ready = self._pool.submit(_ready)
        finally:
            if main:
                signal.signal(signal.SIGINT, before)
        await self._result(ready)
        return self

    async def __aexit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                        tb: TracebackType | None) -> None:
        pool, self._pool = self._pool, None
        if pool is not None:
            pool.shutdown(wait=False, cancel_futures=True)

    async def add(self, position_enu_m: tuple[float, float, float],
                  range_m: float) -> list[LiveEstimate]:
        """Every tracker's estimate after one more anchor (primary first)."""
        assert self._pool is not None, "not started"
        return await self._result(self._pool.submit(_add, position_enu_m, range_m))

    @staticmethod
    async def _result(future: object) -> list[LiveEstimate]:
        try:
            return await asyncio.wrap_future(future)  # type: ignore[arg-type]
        except BrokenProcessPool as e:
            raise WorkerError(f"the estimators' worker process died ({e}); the field log "
                              "holds every measurement so far") from e
