"""Drive a fuzz flight: inject a seeded stream of hostile datagrams through a UdpMitm (and one
flood on request) in a thread, and follow a process's peak resident memory."""

from __future__ import annotations

import contextlib
import random
import threading
from collections import Counter
from collections.abc import Callable
from types import TracebackType

import psutil
from fuzz_frames import Generator, mixed
from udp_mitm import Side, UdpMitm

SAMPLE_INTERVAL_S = 0.1


class Injector:
    """Injects datagrams from ``generators`` toward ``side`` of ``mitm`` at about ``rate_hz``
    per second until stopped; ``flood()`` adds one burst of ``flood_size`` datagrams from
    ``flood_generators`` (default: the same) as fast as the socket takes them. ``counts``
    holds the datagrams injected per category."""

    def __init__(self, mitm: UdpMitm | Callable[[bytes], None], side: Side,
                 generators: dict[str, Generator], *, seed: int, rate_hz: float = 200.0,
                 flood_size: int = 3000, flood_generators: dict[str, Generator] | None = None,
                 ) -> None:
        self._send: Callable[[bytes], None] = (
            (lambda data: mitm.inject(side, data)) if isinstance(mitm, UdpMitm) else mitm)
        self._stream = mixed(random.Random(seed), generators)
        self._flood_stream = mixed(random.Random(seed + 1), flood_generators or generators)
        self._period_s = 1.0 / rate_hz
        self._flood_size = flood_size
        self._flood = threading.Event()
        self._stop = threading.Event()
        self.flooded = threading.Event()
        self.counts: Counter[str] = Counter()
        self._thread = threading.Thread(target=self._run, name="fuzz-injector", daemon=True)

    def flood(self) -> None:
        """Ask for the burst (sent once, from the injector's thread)."""
        self._flood.set()

    def _run(self) -> None:
        while not self._stop.wait(self._period_s):
            name, data = next(self._stream)
            self._send(data)
            self.counts[name] += 1
            if self._flood.is_set() and not self.flooded.is_set():
                for _ in range(self._flood_size):
                    name, data = next(self._flood_stream)
                    self._send(data)
                    self.counts[f"flood:{name}"] += 1
                self.flooded.set()

    def __enter__(self) -> Injector:
        self._thread.start()
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self._stop.set()
        self._thread.join(timeout=5.0)


class PeakRss:
    """The resident memory (bytes) of process ``pid``: ``baseline`` when entered, ``peak``
    over samples every SAMPLE_INTERVAL_S seconds until left."""

    def __init__(self, pid: int) -> None:
        self._process = psutil.Process(pid)
        self.baseline = self.peak = self._process.memory_info().rss
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="peak-rss", daemon=True)

    @property
    def growth_mib(self) -> float:
        """Peak minus baseline, MiB."""
        return (self.peak - self.baseline) / 2**20

    def _run(self) -> None:
        while not self._stop.wait(SAMPLE_INTERVAL_S):
            try:
                self.peak = max(self.peak, self._process.memory_info().rss)
            except psutil.NoSuchProcess:
                return

    def __enter__(self) -> PeakRss:
        self._thread.start()
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        with contextlib.suppress(psutil.NoSuchProcess):
            self.peak = max(self.peak, self._process.memory_info().rss)
