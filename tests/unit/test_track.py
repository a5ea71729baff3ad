"""The position ring buffer of a flight."""

from __future__ import annotations

import asyncio

from companion.flight.track import PositionTrack, nearest_at_altitude
from companion.flight.types import Position


def _report(i: int) -> Position:
    return Position(lat_deg=0.0, lon_deg=float(i), alt_amsl_m=0.0, alt_rel_m=0.0,
                    t_mono_s=float(i))


def test_nearest_and_wraparound() -> None:
    track = PositionTrack(capacity=4)
    assert len(track) == 0
    for i in range(6):  # 0 and 1 are overwritten by 4 and 5
        track.append(_report(i), (10.0 * i, 0.0, 20.0))
    assert len(track) == 4
    report, enu = track.nearest((1.0, 0.0, 20.0))
    assert report.t_mono_s == 2.0  # the oldest kept, not the overwritten 0
    assert enu == (20.0, 0.0, 20.0)
    report, _ = track.nearest((49.0, 0.0, 20.0))
    assert report.t_mono_s == 5.0


def test_nearest_since_a_time() -> None:
    track = PositionTrack(capacity=8)
    assert track.nearest((0.0, 0.0, 0.0)) is None
    for i in range(6):  # an out-and-back pass: 0..50 m east, times 0..5
        track.append(_report(i), (10.0 * i, 0.0, 20.0))
    for i in range(6, 8):
        track.append(_report(i), (10.0 * (10 - i), 0.0, 20.0))  # 40, 30 m on the way back
    report, _ = track.nearest((31.0, 0.0, 20.0))
    assert report.t_mono_s == 3.0  # the first pass
    report, _ = track.nearest((31.0, 0.0, 20.0), since_s=6.0)
    assert report.t_mono_s == 7.0  # only the way back counts
    assert track.nearest((31.0, 0.0, 20.0), since_s=9.0) is None


async def test_a_climbing_vehicle_is_read_at_the_waypoints_altitude() -> None:
    """The survey starts above home: the climb enters the first waypoint's acceptance radius
    below its altitude; the position used is the first one at the altitude, when it comes."""
    track = PositionTrack()

    def report(t: float, up: float, east: float = 0.0) -> None:
        track.append(Position(lat_deg=0.0, lon_deg=0.0, alt_amsl_m=up, alt_rel_m=up,
                              t_mono_s=t), (east, 0.0, up))

    for k, up in enumerate((5.0, 12.0, 18.5)):  # climbing under the waypoint at 20 m
        report(float(k), up)

    async def climb_on() -> None:
        await asyncio.sleep(0.1)
        report(3.0, 19.8, east=1.8)  # at the altitude, 1.8 m on
        report(4.0, 20.0, east=10.0)

    climbing = asyncio.create_task(climb_on())
    found = await nearest_at_altitude(track, (0.0, 0.0, 20.0), since_s=0.0)
    await climbing
    assert found is not None
    assert found[1] == (1.8, 0.0, 19.8)  # not the 18.5 m one, nearer in 3D (1.5 m)
    assert track.nearest((0.0, 0.0, 20.0))[1] == (0.0, 0.0, 18.5)  # what it took before


async def test_a_waypoint_at_its_altitude_is_read_at_once() -> None:
    track = PositionTrack()
    track.append(Position(lat_deg=0.0, lon_deg=0.0, alt_amsl_m=19.8, alt_rel_m=19.8,
                          t_mono_s=0.0), (0.5, 0.0, 19.8))
    found = await asyncio.wait_for(nearest_at_altitude(track, (0.0, 0.0, 20.0), 0.0), 0.05)
    assert found is not None
    assert found[1] == (0.5, 0.0, 19.8)
