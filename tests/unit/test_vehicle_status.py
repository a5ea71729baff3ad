"""The flight's live status and its ``vehicle`` records (companion.flight.status)."""

from __future__ import annotations

import asyncio

import pytest

from companion.fieldlog import VehicleStatus
from companion.flight.status import LiveStatus, log_status, status_period_s
from companion.flight.types import Position


def _position(t_s: float) -> Position:
    return Position(lat_deg=35.0, lon_deg=-78.0, alt_amsl_m=120.0, alt_rel_m=20.0, t_mono_s=t_s)


def test_a_record_per_new_position_with_the_newest_values() -> None:
    status = LiveStatus(time_scale=2.0)
    assert status.record() is None  # no position yet
    status.update_position(_position(1.0), (0.0, 0.0, 20.0))
    status.update_heading(370.0)
    status.update_battery(float("nan"))
    first = status.record()
    assert first is not None
    assert first.heading_deg == pytest.approx(10.0)
    assert first.battery_pct is None  # NaN: the vehicle did not say
    assert first.ground_speed_m_s is None
    assert status.record() is None  # nothing new: no stale repeat
    status.link_ok, status.flight_mode = False, "HOLD"
    status.update_battery(55.0)
    status.update_position(_position(2.0), (6.0, 8.0, 20.0))
    second = status.record()
    assert second is not None
    # 10 m in 1 s of the companion's clock is 2 s of the vehicle's at 2x
    assert second.ground_speed_m_s == pytest.approx(5.0)
    assert (second.link, second.flight_mode, second.battery_pct) == ("lost", "HOLD", 55.0)


def test_the_period_is_vehicle_time_with_a_floor() -> None:
    assert status_period_s(1.0) == pytest.approx(0.5)
    assert status_period_s(4.0) == pytest.approx(0.125)
    assert status_period_s(50.0) == pytest.approx(0.1)


async def test_the_heading_is_read_just_before_each_record_and_only_for_one() -> None:
    status = LiveStatus(time_scale=5.0)  # a record every 0.1 s
    written: list[VehicleStatus] = []
    reads: list[int] = []
    wrote = asyncio.Event()

    def write(record: VehicleStatus) -> None:
        written.append(record)
        wrote.set()

    async def heading_deg() -> float:  # the vehicle turning 10 degrees a read
        reads.append(len(written))
        return 10.0 * len(reads)

    task = asyncio.create_task(log_status(status, write, heading_deg))
    await asyncio.sleep(0.35)
    assert written == []  # no position: no record,
    assert reads == []  # and no read
    for t in range(3):
        wrote.clear()
        status.update_position(_position(float(t)), (float(t), 0.0, 20.0))
        await asyncio.wait_for(wrote.wait(), 2.0)
    await asyncio.sleep(0.25)  # no new position: nothing read or written
    task.cancel()
    assert [r.heading_deg for r in written] == [10.0, 20.0, 30.0]
    assert reads == [0, 1, 2]  # one read for each record, made before it
