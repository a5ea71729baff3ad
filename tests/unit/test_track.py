"""The position ring buffer of a flight."""

from __future__ import annotations

from companion.flight.track import PositionTrack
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
