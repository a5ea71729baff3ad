"""The flight's telemetry watchers: each change they see is a logged event, nothing more.

Link loss and recovery (from the position reports), flight mode, armed and landed state, a
low battery, and MAVSDK dropping subscription callbacks (telemetry lost before it reached us).
The link, the flight mode and the battery also go into the flight's
:class:`~companion.flight.status.LiveStatus`, which the ``vehicle`` records carry.
"""

from __future__ import annotations

import asyncio
from collections.abc import AsyncIterator, Callable
from typing import Any

from companion.flight.status import LiveStatus
from companion.flight.types import EventLog
from companion.flight.vehicle import MavsdkVehicle

LINK_TIMEOUT_S = 3.0
LOW_BATTERY_PCT = 20.0


async def watch_link(position_seen: asyncio.Event, event: EventLog, status: LiveStatus) -> None:
    """Log link loss after LINK_TIMEOUT_S without a position, and its recovery. (A timeout
    around the telemetry iterator itself would close it: waiting is on an Event.)"""
    lost = False
    while True:
        try:
            async with asyncio.timeout(None if lost else LINK_TIMEOUT_S):
                await position_seen.wait()
        except TimeoutError:
            lost, status.link_ok = True, False
            event("link_lost", silent_s=LINK_TIMEOUT_S)
            continue
        position_seen.clear()
        if lost:
            lost, status.link_ok = False, True
            event("link_regained")


async def watch_state(vehicle: MavsdkVehicle, event: EventLog, status: LiveStatus) -> None:
    """Log every change of flight mode, armed and landed state, a low battery, and each of
    MAVSDK's dropped-callback warnings (``callbacks_dropped``, ``so_far``: its running count)."""
    async def changes(name: str, stream: AsyncIterator[Any],
                      keep: Callable[[Any], None] | None = None) -> None:
        last = None
        async for value in stream:
            if value != last:
                event(name, value=value)
                last = value
                if keep is not None:
                    keep(value)

    def keep_mode(mode: str) -> None:
        status.flight_mode = mode

    async def battery() -> None:
        warned = False
        async for pct in vehicle.battery_percentages():
            status.update_battery(pct)
            if not warned and pct < LOW_BATTERY_PCT:
                warned = True
                event("battery_low", remaining_pct=pct)

    async def drops() -> None:
        async for so_far in vehicle.dropped_callback_counts():
            event("callbacks_dropped", so_far=so_far)

    async with asyncio.TaskGroup() as tg:
        tg.create_task(drops())
        tg.create_task(changes("flight_mode", vehicle.flight_modes(), keep_mode))
        tg.create_task(changes("armed", vehicle.armed_states()))
        tg.create_task(changes("landed_state", vehicle.landed_states()))
        tg.create_task(battery())
