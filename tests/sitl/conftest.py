"""Fixtures for flying sitl_stub with the real MAVSDK library over loopback UDP.

Every test gets its own free UDP port, so tests cannot collide.
"""

from __future__ import annotations

from collections.abc import AsyncIterator, Awaitable, Callable
from typing import Any

import pytest
from mavsdk import LogLevel, log_subscribe
from sitl_helpers import HOME, free_udp_port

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

    Keyword arguments other than ``speedup`` and ``faults`` go to VehicleConfig. All stubs are
    stopped when the test ends.
    """
    stubs: list[SitlStub] = []

    async def start(
        port: int, *, speedup: float = 50.0, faults: LinkFaults | None = None, **vehicle: Any
    ) -> SitlStub:
        vehicle.setdefault("home", HOME)
        config = StubConfig(
            vehicle=VehicleConfig(**vehicle),
            connect=f"udpout:127.0.0.1:{port}",
            speedup=speedup,
            faults=faults or LinkFaults(),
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
