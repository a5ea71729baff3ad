"""A UDP man in the middle for tests: forwards datagrams both ways between two endpoints on
127.0.0.1 and injects datagrams toward either side from the socket that faces it, so the target
sees them from its real peer's address (the hostile case: a sender on the link itself).

::

    side A  <-->  a_sock [UdpMitm] b_sock  <-->  side B

Side A sends to ``a_port`` and side B to ``b_port``. A side that listens (``udpin``) is given
by its address; a side that sends first (``udpout``) is learned from its first datagram (then
from its latest). Forwarding runs in a thread blocked in ``select``; ``inject`` may be called
from any thread.
"""

from __future__ import annotations

import select
import socket
import threading
import time
from collections.abc import Callable
from types import TracebackType
from typing import Literal

Side = Literal["a", "b"]
Address = tuple[str, int]
SELECT_TIMEOUT_S = 0.05
MAX_DATAGRAM = 65_535


class UdpMitm:
    """Forward between side A (``a``: its address, or None to learn it) and side B (``b``).

    ``tap(side, datagram)``, if given, sees every forwarded datagram with the side it came from
    (in the forwarding thread), e.g. to capture frames for a replay.
    """

    def __init__(self, *, a: Address | None = None, b: Address | None = None,
                 tap: Callable[[Side, bytes], None] | None = None) -> None:
        self._socks: dict[Side, socket.socket] = {}
        for side in ("a", "b"):
            sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            sock.bind(("127.0.0.1", 0))
            self._socks[side] = sock
        self._peers: dict[Side, Address | None] = {"a": a, "b": b}
        self._tap = tap
        self.forwarded: dict[Side, int] = {"a": 0, "b": 0}
        """Datagrams forwarded from each side."""
        self.injected: dict[Side, int] = {"a": 0, "b": 0}
        """Datagrams injected toward each side."""
        self._running = True
        self._thread = threading.Thread(target=self._run, name="udp-mitm", daemon=True)

    @property
    def a_port(self) -> int:
        """The port side A sends to."""
        return int(self._socks["a"].getsockname()[1])

    @property
    def b_port(self) -> int:
        """The port side B sends to."""
        return int(self._socks["b"].getsockname()[1])

    def peer(self, side: Side) -> Address | None:
        """Side ``side``'s address (None while a learned side has not sent yet)."""
        return self._peers[side]

    def wait_peer(self, side: Side, timeout_s: float = 10.0) -> Address:
        """Side ``side``'s address, waiting up to ``timeout_s`` seconds for it to send."""
        deadline = time.monotonic() + timeout_s
        while (peer := self._peers[side]) is None:
            if time.monotonic() > deadline:
                raise TimeoutError(f"side {side} sent nothing within {timeout_s} s")
            time.sleep(0.01)
        return peer

    def inject(self, side: Side, datagram: bytes) -> None:
        """Send ``datagram`` toward ``side`` from the socket facing it (its peer's address)."""
        peer = self._peers[side]
        if peer is None:
            raise RuntimeError(f"side {side} has not sent yet: nowhere to inject")
        try:
            self._socks[side].sendto(datagram, peer)
        except OSError:
            return  # the side is gone, or the socket buffer is full: lost, as on a radio
        self.injected[side] += 1

    def _run(self) -> None:
        other: dict[Side, Side] = {"a": "b", "b": "a"}
        by_fd = {sock.fileno(): side for side, sock in self._socks.items()}
        while self._running:
            readable, _, _ = select.select(list(by_fd), [], [], SELECT_TIMEOUT_S)
            for fd in readable:
                side = by_fd[fd]
                try:
                    data, sender = self._socks[side].recvfrom(MAX_DATAGRAM)
                except OSError:
                    continue  # an ICMP port-unreachable from an earlier send
                self._peers[side] = sender
                if self._tap is not None:
                    self._tap(side, data)
                to = other[side]
                target = self._peers[to]
                if target is not None:
                    try:
                        self._socks[to].sendto(data, target)
                    except OSError:
                        continue
                    self.forwarded[side] += 1

    def __enter__(self) -> UdpMitm:
        self._thread.start()
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self._running = False
        self._thread.join(timeout=2.0)
        for sock in self._socks.values():
            sock.close()
