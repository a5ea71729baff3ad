"""The position ring buffer of a flight, and how a waypoint's position is chosen from it."""

from __future__ import annotations

import asyncio

import pytest

from companion.flight.track import ALTITUDE_TOLERANCE_M, PositionTrack, nearest_at_altitude
from companion.flight.types import Position


def _report(i: int) -> Position:
    return Position(lat_deg=0.0, lon_deg=float(i), alt_amsl_m=20.0, alt_rel_m=20.0,
                    t_mono_s=float(i))


def _append(track: PositionTrack, t: float, east: float, alt_rel: float,
            home_up: float = 0.0) -> None:
    """A report at ``alt_rel`` above home; its ENU up is that plus home's up in the origin's
    frame (``home_up``: home above the origin, metres)."""
    track.append(Position(lat_deg=0.0, lon_deg=0.0, alt_amsl_m=alt_rel + home_up,
                          alt_rel_m=alt_rel, t_mono_s=t), (east, 0.0, alt_rel + home_up))


def test_nearest_and_wraparound() -> None:
    track = PositionTrack(capacity=4)
    assert len(track) == 0
    for i in range(6):  # 0 and 1 are overwritten by 4 and 5
        track.append(_report(i), (10.0 * i, 0.0, 20.0))
    assert len(track) == 4
    found = track.nearest((1.0, 0.0, 20.0))
    assert found is not None
    assert found.report.t_mono_s == 2.0  # the oldest kept, not the overwritten 0
    assert found.enu_m == (20.0, 0.0, 20.0)
    assert found.distance_m == pytest.approx(19.0)
    found = track.nearest((49.0, 0.0, 20.0))
    assert found is not None  # on the line from 40 m (t 4) to 50 m (t 5): its closest approach
    assert found.report.t_mono_s == pytest.approx(4.9)
    assert found.enu_m == pytest.approx((49.0, 0.0, 20.0))
    assert found.distance_m == pytest.approx(0.0)


def test_nearest_since_a_time() -> None:
    track = PositionTrack(capacity=8)
    assert track.nearest((0.0, 0.0, 0.0)) is None
    for i in range(6):  # an out-and-back pass: 0..50 m east, times 0..5
        track.append(_report(i), (10.0 * i, 0.0, 20.0))
    for i in range(6, 8):
        track.append(_report(i), (10.0 * (10 - i), 0.0, 20.0))  # 40, 30 m on the way back
    found = track.nearest((31.0, 0.0, 20.0))
    assert found is not None
    assert found.report.t_mono_s == pytest.approx(3.1)  # the first pass
    found = track.nearest((31.0, 0.0, 20.0), since_s=6.0)
    assert found is not None
    assert found.report.t_mono_s == pytest.approx(6.9)  # only the way back counts
    assert track.nearest((31.0, 0.0, 20.0), since_s=9.0) is None


async def test_a_climbing_vehicle_is_read_at_the_waypoints_altitude() -> None:
    """The survey starts above home: the climb passes under the first waypoint; the position
    used is the first one within the tolerance of its altitude, when it comes."""
    track = PositionTrack()
    for k, up in enumerate((2.0, 8.0, 20.0 - ALTITUDE_TOLERANCE_M - 0.5)):  # under it, climbing
        _append(track, float(k), 0.0, up)

    async def climb_on() -> None:
        await asyncio.sleep(0.1)
        _append(track, 3.0, 4.0, 19.8)  # at the altitude, 4 m on
        _append(track, 4.0, 10.0, 20.0)

    climbing = asyncio.create_task(climb_on())
    found = await nearest_at_altitude(track, (0.0, 0.0, 20.0), since_s=0.0)
    await climbing
    assert found is not None
    assert found.enu_m == (4.0, 0.0, 19.8)  # not the one 3.5 m below it, nearer in 3D
    nearest = track.nearest((0.0, 0.0, 20.0))
    assert nearest is not None  # at any height: on the climb's line from 16.5 m up to 19.8 m
    assert 16.5 < nearest.report.alt_rel_m < 19.8
    assert nearest.distance_m < 3.5


async def test_a_waypoint_at_its_altitude_is_read_at_once() -> None:
    track = PositionTrack()
    _append(track, 0.0, 0.5, 19.8)
    found = await asyncio.wait_for(nearest_at_altitude(track, (0.0, 0.0, 20.0), 0.0), 0.05)
    assert found is not None
    assert found.enu_m == (0.5, 0.0, 19.8)


async def test_a_cruise_half_a_metre_low_is_read_where_it_passed() -> None:
    """Real PX4 cruises 0.3-0.6 m below the mission altitude: the pass 1.7 m from the waypoint
    at 19.4 m is the one taken, never a report at 20 m farther on (the old 0.5 m floor took
    one 23 m away)."""
    track = PositionTrack()
    for k, east in enumerate(range(-30, 31)):  # a leg through the waypoint at (0, 0)
        alt = 20.0 if abs(east) > 22 else 19.4
        track.append(Position(lat_deg=0.0, lon_deg=0.0, alt_amsl_m=alt, alt_rel_m=alt,
                              t_mono_s=float(k)), (float(east), 1.7, alt))
    found = await asyncio.wait_for(nearest_at_altitude(track, (0.0, 0.0, 20.0), 0.0), 0.05)
    assert found is not None
    assert found.enu_m == (0.0, 1.7, 19.4)
    assert found.distance_m == pytest.approx((1.7**2 + 0.6**2) ** 0.5)


async def test_an_origin_below_home_changes_nothing() -> None:
    """A survey planned from a map with its origin 15 m below home (flown from a hill): the
    vehicle's ENU up is 35 m, its height above home 20 m; the waypoint (20 m above home) is
    matched by that height, and the measurement keeps its ENU position."""
    track = PositionTrack()
    _append(track, 0.0, 0.3, 19.6, home_up=15.0)
    _append(track, 1.0, 30.0, 19.6, home_up=15.0)
    found = await asyncio.wait_for(nearest_at_altitude(track, (0.0, 0.0, 20.0), 0.0), 0.05)
    assert found is not None
    assert found.enu_m == (0.3, 0.0, 34.6)
    assert found.distance_m == pytest.approx(0.5)


def test_a_pass_with_reports_dropped_is_placed_where_it_was() -> None:
    """A 10 m/s pass 1.5 m north of the waypoint with the reports of 0.6 s dropped (a loaded
    link): the measurement is at the closest approach on the line between the reports around
    the gap (0.0, 1.5), not at a report 3 m along the track; its time and WGS84 position are
    interpolated with it."""
    track = PositionTrack()
    for k, east in enumerate((-9.0, -6.0, -3.0, 3.0, 6.0, 9.0)):  # -3 m to 3 m: 0.6 s lost
        track.append(Position(lat_deg=1.5e-5, lon_deg=east * 1e-5, alt_amsl_m=20.0,
                              alt_rel_m=20.0, t_mono_s=k * 0.3), (east, 1.5, 20.0))
    found = track.nearest((0.0, 0.0, 20.0))
    assert found is not None
    assert found.enu_m == pytest.approx((0.0, 1.5, 20.0))
    assert found.distance_m == pytest.approx(1.5)
    assert found.report.t_mono_s == pytest.approx(0.75)
    assert found.report.lon_deg == pytest.approx(0.0)


def test_reports_an_outage_apart_are_not_joined() -> None:
    """Two reports 40 m apart (a link outage across a turn) are not a straight line: the pass
    is the nearer report, and the miss is logged as far as it was."""
    track = PositionTrack()
    track.append(_report(0), (-20.0, 0.0, 20.0))
    track.append(_report(1), (20.0, 0.0, 20.0))
    found = track.nearest((0.0, 0.0, 20.0))
    assert found is not None
    assert found.distance_m == pytest.approx(20.0)
    assert found.report.t_mono_s == 0.0
