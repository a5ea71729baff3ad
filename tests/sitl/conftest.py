"""Fixtures for flying sitl_stub with the real MAVSDK library over loopback UDP.

Every test gets its own free UDP port, so tests cannot collide.
"""

from __future__ import annotations

import subprocess
from collections.abc import AsyncIterator, Awaitable, Callable, Iterator
from contextlib import ExitStack
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest
from mavsdk import LogLevel, log_subscribe
from sitl_helpers import HOME, MavClient, free_udp_port, mav_client, stub_process

from sitl_stub import LinkFaults, SitlStub, StubConfig, VehicleConfig


def _quiet_mavsdk(level: LogLevel, _msg: str, _file: str, _line: int) -> bool:
    """Keep MAVSDK's warnings and errors, drop its debug chatter (True = handled)."""
    return level < LogLevel.WARN


log_subscribe(_quiet_mavsdk)


@pytest.fixture
def port() -> int:
    """A free UDP port for this test's MAVSDK (or pymavlink) client to listen on."""
    return free_udp_port()


@pytest.fixture
async def start_stub() -> AsyncIterator[Callable[..., Awaitable[SitlStub]]]:
    """Start in-process stubs: ``await start_stub(port, profile=PX4, speedup=50, ...)``.

    Keyword arguments other than ``speedup``, ``faults``, ``signing_key`` and
    ``require_signed`` go to VehicleConfig. All stubs are stopped when the test ends.
    """
    stubs: list[SitlStub] = []

    async def start(
        port: int, *, speedup: float = 50.0, faults: LinkFaults | None = None,
        signing_key: bytes | None = None, require_signed: bool = False, **vehicle: Any
    ) -> SitlStub:
        vehicle.setdefault("home", HOME)
        config = StubConfig(
            vehicle=VehicleConfig(**vehicle),
            connect=f"udpout:127.0.0.1:{port}",
            speedup=speedup,
            faults=faults or LinkFaults(),
            signing_key=signing_key,
            require_signed=require_signed,
        )
        stub = SitlStub(config)
        await stub.start()
        stubs.append(stub)
        return stub

    try:
        yield start
    finally:
        for stub in stubs:
            await stub.stop()


@dataclass(frozen=True)
class CliStub:
    """A ``python -m sitl_stub`` child process and the pymavlink clients it sends to."""

    clients: list[MavClient]  # client i listens on the port of vehicle i
    process: subprocess.Popen[bytes]
    log_path: Path

    @property
    def client(self) -> MavClient:
        """The client of the first vehicle."""
        return self.clients[0]


def _listening_clients(stack: ExitStack, count: int) -> tuple[int, list[MavClient]]:
    """The first of ``count`` adjacent free UDP ports (the CLI's ``--count`` layout) and a
    pymavlink client listening on each; ``stack`` closes them."""
    while True:
        port = free_udp_port()
        attempt = ExitStack()
        try:
            clients = [attempt.enter_context(mav_client(port + i)) for i in range(count)]
        except OSError:
            attempt.close()
            continue
        stack.enter_context(attempt)
        return port, clients


@pytest.fixture
def start_cli_stub(tmp_path: Path) -> Iterator[Callable[..., CliStub]]:
    """Start the CLI stub with pymavlink clients listening where it sends:
    ``start_cli_stub("--autopilot", "ardupilot", "--speedup", "10", count=2)``.

    ``count`` vehicles (``--count``) send to ``count`` adjacent free ports, one client each; it
    returns once every client has heard a HEARTBEAT. The process is stopped with SIGINT, then
    the clients are closed, when the test ends; its output is in ``log_path``.
    """
    with ExitStack() as stack:

        def start(*args: str, count: int = 1) -> CliStub:
            port, clients = _listening_clients(stack, count)
            log_path = tmp_path / f"stub-{port}.log"
            count_args = ("--count", str(count)) if count > 1 else ()
            process = stack.enter_context(
                stub_process(log_path, "--connect", f"udpout:127.0.0.1:{port}", *count_args, *args)
            )
            for client in clients:
                client.wait_vehicle()
            return CliStub(clients=clients, process=process, log_path=log_path)

        yield start
