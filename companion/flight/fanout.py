"""One telemetry subscription shared by every reader of it.

MAVSDK queues one user callback per subscription per message, and drops callbacks once about
a hundred wait (its "Dropping subscription callbacks" warning). Each callback has to take
Python's GIL from whatever else runs, so two readers of the position stream subscribing on
their own cost twice the callbacks for the same GLOBAL_POSITION_INT. :class:`Fanout` makes
one subscription and hands each item to every reader that is listening.
"""

from __future__ import annotations

import asyncio
from collections.abc import AsyncIterator, Callable
from typing import Generic, TypeVar

T = TypeVar("T")


class _End:
    """What a reader's queue receives when the source stops: its error, or None if it ended."""

    def __init__(self, error: BaseException | None) -> None:
        self.error = error


class Fanout(Generic[T]):
    """A source iterator read once and given to many readers.

    Each :meth:`subscribe` gets every item from the moment it joins. The source starts with
    the first reader and is closed when the last one leaves (or at :meth:`close`), so the
    MAVSDK subscription lives exactly as long as someone reads it. A source that fails ends
    every reader with its error.
    """

    def __init__(self, source: Callable[[], AsyncIterator[T]]) -> None:
        self._source = source
        self._queues: set[asyncio.Queue[T | _End]] = set()
        self._pump: asyncio.Task[None] | None = None

    async def subscribe(self) -> AsyncIterator[T]:
        """Every item from now on, until the source ends (or its error is raised)."""
        queue: asyncio.Queue[T | _End] = asyncio.Queue()
        self._queues.add(queue)
        if self._pump is None:
            self._pump = asyncio.get_running_loop().create_task(self._run())
        try:
            while True:
                item = await queue.get()
                if isinstance(item, _End):
                    if item.error is not None:
                        raise item.error
                    return
                yield item
        finally:
            self._queues.discard(queue)
            if not self._queues:
                await self.close()

    async def close(self) -> None:
        """Stop the source and wait until it has; readers still listening end (the next
        reader starts the source again)."""
        pump, self._pump = self._pump, None
        if pump is not None:
            pump.cancel()
            await asyncio.wait([pump])
        for queue in tuple(self._queues):
            queue.put_nowait(_End(None))

    async def _run(self) -> None:
        error: BaseException | None = None
        try:
            async for item in self._source():
                for queue in tuple(self._queues):
                    queue.put_nowait(item)
        except Exception as e:  # handed to the readers, who raise it
            error = e
        for queue in tuple(self._queues):
            queue.put_nowait(_End(error))
        self._pump = None
