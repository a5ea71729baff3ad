"""The SUB socket on a GNU Radio ZMQ PUB Sink, and the items of one reading as they arrive.

A background thread keeps the socket drained and stamps each message on arrival
(``time.monotonic()``), so what a reading sees is what the flowgraph is publishing now, not a
queue of old messages; a reading collects the items that arrive after it starts.
"""

from __future__ import annotations

import asyncio
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

from companion.errors import ConfigError, ReceiverError
from companion.radio.gnuradio_zmq.wire import WireError, items
from companion.radio.iq_power import missing_package

if TYPE_CHECKING:
    import zmq

PACKAGE = "pyzmq (a dependency of sssl-companion: pip install pyzmq)"
POLL_S = 0.05
"""How often the receiver thread wakes without a message (seconds): the silence check and
``close`` wait at most this long."""


def import_zmq() -> Any:
    """The pyzmq module; ConfigError naming the package when it is not installed."""
    try:
        import zmq
    except ImportError as e:
        raise missing_package(PACKAGE, "zmq", "zmq", e) from e
    return zmq


@dataclass(kw_only=True)
class Collection:
    """The items of one reading as they arrive (monotonic seconds throughout): complete at
    ``items_needed`` items once ``until_s`` has passed; the arrival times of the first and the
    last message taken."""

    items_needed: int
    started_s: float
    until_s: float
    done: Callable[[Collection | BaseException], None]
    chunks: list[npt.NDArray[Any]] = field(default_factory=list)
    count: int = 0
    first_s: float = math.nan
    last_s: float = math.nan

    def add(self, chunk: npt.NDArray[Any], t_s: float) -> bool:
        """Take a message's items; True when the reading is complete."""
        if self.count == 0:
            self.first_s = t_s
        self.chunks.append(chunk.copy())
        self.count += chunk.size
        self.last_s = t_s
        return self.count >= self.items_needed and t_s >= self.until_s

    def quiet_s(self, now_s: float) -> float:
        """Seconds since the last message taken, or since the start before the first."""
        return now_s - (self.last_s if self.count else self.started_s)

    def values(self) -> npt.NDArray[Any]:
        """Every item taken, in arrival order."""
        return np.concatenate(self.chunks)


class Subscriber:
    """A SUB socket on a GNU Radio PUB sink, drained by a daemon thread that owns it: each
    message is stamped on arrival and given to the reading in progress, or dropped."""

    def __init__(self, *, address: str, dtype: np.dtype[Any], pass_tags: bool, key: str,
                 timeout_s: float) -> None:
        lib = import_zmq()
        self.address, self.dtype, self.pass_tags, self.key, self.timeout_s = (
            address, dtype, pass_tags, key, timeout_s)
        self._zmq = lib
        self._context = lib.Context()
        self._socket: zmq.Socket[Any] = self._context.socket(lib.SUB)
        try:
            self._socket.setsockopt(lib.LINGER, 0)
            self._socket.setsockopt(lib.SUBSCRIBE, key.encode())
            self._socket.connect(address)
        except lib.ZMQError as e:
            self._socket.close()
            self._context.term()
            raise ConfigError("radio.options.address", f"{address!r}: {e}") from e
        self._lock = threading.Lock()
        self._collection: Collection | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=f"zmq {address}", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        poller = self._zmq.Poller()
        poller.register(self._socket, self._zmq.POLLIN)
        try:
            while not self._stop.is_set():
                if poller.poll(POLL_S * 1000):
                    frames = self._socket.recv_multipart(copy=False)
                    self._received(frames[-1].buffer, time.monotonic())
                else:
                    self._check_silence(time.monotonic())
        finally:
            self._socket.close()
            self._context.term()

    def _received(self, data: memoryview, t_s: float) -> None:
        with self._lock:
            collection = self._collection
            if collection is None:
                return
            try:
                complete = collection.add(items(data, self.dtype, self.pass_tags), t_s)
            except WireError as e:
                self._finish(ReceiverError(f"zmq {self.address}: {e}"))
                return
            if complete:
                self._finish(collection)

    def _check_silence(self, now_s: float) -> None:
        with self._lock:
            collection = self._collection
            if collection is not None and collection.quiet_s(now_s) > self.timeout_s:
                got = (f"{collection.count} of {collection.items_needed} items, then "
                       if collection.count else "")
                key = f" with key {self.key!r}" if self.key else ""
                self._finish(ReceiverError(
                    f"zmq {self.address}: {got}no message{key} for {self.timeout_s:g} s "
                    "(radio.options.timeout_s): is the flowgraph running, its PUB sink at "
                    "that address?"))

    def _finish(self, result: Collection | BaseException) -> None:
        """Hand ``result`` to the waiting reading and end it (the lock held)."""
        if self._collection is not None:
            self._collection.done(result)
            self._collection = None

    async def collect(self, items_needed: int, min_duration_s: float) -> Collection:
        """The items arriving from now on: at least ``items_needed``, until at least
        ``min_duration_s`` seconds from now; ReceiverError after ``timeout_s`` without a
        message. Never blocks the event loop: the thread settles a future."""
        loop = asyncio.get_running_loop()
        future: asyncio.Future[Collection] = loop.create_future()

        def done(result: Collection | BaseException) -> None:
            loop.call_soon_threadsafe(_settle, future, result)

        now_s = time.monotonic()
        collection = Collection(items_needed=items_needed, started_s=now_s,
                                until_s=now_s + min_duration_s, done=done)
        with self._lock:
            if self._collection is not None:
                raise ReceiverError(f"zmq {self.address}: a reading is already in progress")
            self._collection = collection
        try:
            return await future
        finally:  # cancelled (the caller's timeout): stop collecting
            with self._lock:
                if self._collection is collection:
                    self._collection = None

    def close(self) -> None:
        """Stop the thread (it closes the socket); blocks up to ``POLL_S``."""
        self._stop.set()
        self._thread.join()


def _settle(future: asyncio.Future[Collection], result: Collection | BaseException) -> None:
    if future.done():  # cancelled: the reading timed out in the caller
        return
    if isinstance(result, BaseException):
        future.set_exception(result)
    else:
        future.set_result(result)
