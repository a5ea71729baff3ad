"""Fanout: one source subscription, every item to every reader listening, the source closed
when the last reader leaves, its error raised in every reader."""

from __future__ import annotations

import asyncio
from collections.abc import AsyncIterator

import pytest

from companion.flight.fanout import Fanout


class Source:
    """An async source that counts its subscriptions and notes when each is closed."""

    def __init__(self, fail_after: int | None = None) -> None:
        self.opened = 0
        self.closed = 0
        self.fail_after = fail_after
        self.feed: asyncio.Queue[int] = asyncio.Queue()

    async def __call__(self) -> AsyncIterator[int]:
        self.opened += 1
        try:
            sent = 0
            while True:
                if self.fail_after is not None and sent == self.fail_after:
                    raise ConnectionError("link gone")
                yield await self.feed.get()
                sent += 1
        finally:
            self.closed += 1


async def take(readers: AsyncIterator[int], count: int) -> list[int]:
    return [await anext(readers) for _ in range(count)]


async def test_two_readers_share_one_subscription_and_each_gets_every_item() -> None:
    source = Source()
    fanout = Fanout(source)
    first, second = fanout.subscribe(), fanout.subscribe()
    both = asyncio.gather(take(first, 3), take(second, 3))
    await asyncio.sleep(0)
    for i in range(3):
        source.feed.put_nowait(i)
    assert await both == [[0, 1, 2], [0, 1, 2]]
    assert source.opened == 1
    await first.aclose()
    assert source.closed == 0  # the second still reads
    await second.aclose()
    assert source.closed == 1
    # a later reader opens the source again
    third = fanout.subscribe()
    pending = asyncio.ensure_future(anext(third))
    await asyncio.sleep(0)
    source.feed.put_nowait(7)
    assert await pending == 7
    assert source.opened == 2
    await third.aclose()
    assert source.closed == 2


async def test_a_reader_joining_late_gets_items_from_then_on() -> None:
    source = Source()
    fanout = Fanout(source)
    early = fanout.subscribe()
    got = asyncio.ensure_future(anext(early))
    await asyncio.sleep(0)
    source.feed.put_nowait(1)
    assert await got == 1
    late = fanout.subscribe()
    both = asyncio.gather(anext(early), anext(late))
    await asyncio.sleep(0)
    source.feed.put_nowait(2)
    assert await both == [2, 2]
    await early.aclose()
    await late.aclose()


async def test_a_cancelled_reader_task_leaves_and_the_last_closes_the_source() -> None:
    source = Source()
    fanout = Fanout(source)

    async def read_all() -> None:
        async for _ in fanout.subscribe():
            pass

    tasks = [asyncio.create_task(read_all()) for _ in range(2)]
    await asyncio.sleep(0.01)
    assert source.opened == 1
    tasks[0].cancel()
    await asyncio.wait([tasks[0]])
    assert source.closed == 0
    tasks[1].cancel()
    await asyncio.wait([tasks[1]])
    assert source.closed == 1


async def test_the_source_error_is_raised_in_every_reader() -> None:
    source = Source(fail_after=1)
    fanout = Fanout(source)
    first, second = fanout.subscribe(), fanout.subscribe()
    both = asyncio.gather(take(first, 1), take(second, 1))
    await asyncio.sleep(0)
    source.feed.put_nowait(5)
    assert await both == [[5], [5]]
    for reader in (first, second):
        with pytest.raises(ConnectionError, match="link gone"):
            await anext(reader)
    assert source.closed == 1


async def test_close_ends_the_readers_still_listening() -> None:
    source = Source()
    fanout = Fanout(source)
    reader = fanout.subscribe()
    pending = asyncio.ensure_future(anext(reader))
    await asyncio.sleep(0.01)
    assert source.opened == 1
    await fanout.close()
    with pytest.raises(StopAsyncIteration):
        await pending
    assert source.closed == 1
