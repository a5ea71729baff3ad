"""Continuous sampling without a vehicle: the position buffer's interpolation, extrapolation and
hold; the reader on a fake clock with the real simulated radio and a real field log, against a
vehicle flying a known straight line."""

from __future__ import annotations

import asyncio
import math
from pathlib import Path

import numpy as np
import pytest

from companion.channel import PathLossModel
from companion.config import Radio
from companion.fieldlog import FieldLogWriter, read_field_log
from companion.flight.sampler import (
    MAX_WALL_RATE_HZ,
    PositionBuffer,
    SampledBin,
    Sampler,
    SamplingSettings,
)
from companion.localization.binning import TRAVEL_STEP_M, bin_by_travel
from companion.radio.driver import RadioContext, RadioReading
from companion.radio.simulated import SimulatedRadio

SPEED_M_S = 10.0
TELEMETRY_S = 0.1  # a report every 0.1 s, as a 10 Hz position stream
TARGET = (40.0, 30.0, 0.0)
CHANNEL = PathLossModel(tx_power_dbm=20.0, pl0_db=40.0, exponent=2.0)  # no shadowing


def truth_at(t: float) -> tuple[float, float, float]:
    """The vehicle: east at SPEED_M_S from the origin at 20 m, from t = 0."""
    return (SPEED_M_S * t, 0.0, 20.0)


def feed(buffer: PositionBuffer, t: float) -> None:
    """Report the truth at time t (lat/lon stand-ins proportional to east, alt_rel = up)."""
    e, n, u = truth_at(t)
    buffer.append(t, (e, n, u), 35.0 + e * 1e-5, -78.0 + n * 1e-5, u)


def test_interpolation_between_reports_is_linear_and_ages_are_to_the_nearest() -> None:
    buffer = PositionBuffer(capacity=16)
    assert buffer.at(1.0) is None
    for k in range(5):
        feed(buffer, k * TELEMETRY_S)
    p = buffer.at(0.13)
    assert p is not None
    assert p.enu_m == pytest.approx(truth_at(0.13))
    assert p.lat_deg == pytest.approx(35.0 + 1.3e-5)
    assert p.age_s == pytest.approx(0.03)
    on_report = buffer.at(0.2)
    assert on_report is not None
    assert on_report.enu_m == pytest.approx(truth_at(0.2))
    assert on_report.age_s == pytest.approx(0.0)


def test_past_the_newest_report_it_extrapolates_then_holds() -> None:
    buffer = PositionBuffer(capacity=16, max_extrapolation_s=0.25)
    for k in range(5):  # reports up to t = 0.4
        feed(buffer, k * TELEMETRY_S)
    ahead = buffer.at(0.5)
    assert ahead is not None
    assert ahead.enu_m == pytest.approx(truth_at(0.5))
    assert ahead.age_s == pytest.approx(0.1)
    far = buffer.at(3.0)  # held at 0.25 s past the newest report
    assert far is not None
    assert far.enu_m == pytest.approx(truth_at(0.65))
    assert far.age_s == pytest.approx(2.6)
    before = buffer.at(-1.0)  # before the oldest: the oldest, held
    assert before is not None
    assert before.enu_m == pytest.approx(truth_at(0.0))
    assert before.age_s == pytest.approx(1.0)


def test_reports_that_arrive_bunched_do_not_fling_the_extrapolation() -> None:
    buffer = PositionBuffer(capacity=16, max_extrapolation_s=0.3)
    for k in range(4):
        feed(buffer, k * TELEMETRY_S)
    # the next report arrives a microsecond after the last, 1 mm further on
    e, n, u = truth_at(0.3)
    buffer.append(0.3 + 1e-6, (e + 0.001, n, u), 35.0, -78.0, u)
    ahead = buffer.at(0.4)
    assert ahead is not None
    assert ahead.enu_m[0] == pytest.approx(truth_at(0.4)[0], abs=0.01)


def test_the_buffer_stays_bounded_and_keeps_the_newest() -> None:
    buffer = PositionBuffer(capacity=8)
    for k in range(100):
        feed(buffer, k * TELEMETRY_S)
    assert 8 <= len(buffer) < 16
    assert buffer.newest_s == pytest.approx(9.9)
    late = buffer.at(9.45)
    assert late is not None
    assert late.enu_m == pytest.approx(truth_at(9.45))
    buffer.append(1.0, (0.0, 0.0, 0.0), 0.0, 0.0, 0.0)  # out of order: dropped
    assert buffer.newest_s == pytest.approx(9.9)


class FakeTime:
    """A clock that moves only when the reader sleeps; the telemetry arrives as it moves."""

    def __init__(self, buffer: PositionBuffer, telemetry: bool = True) -> None:
        self.now = 0.0
        self.buffer = buffer
        self.telemetry = telemetry
        self._reports = 0  # reports at k x TELEMETRY_S, counted to keep the times exact
        self.link_lost_between = (math.inf, math.inf)
        self.end_s = math.inf
        self.ended = asyncio.Event()  # set once the clock passes end_s

    def clock(self) -> float:
        return self.now

    async def sleep(self, dt: float) -> None:
        self.now += dt
        lost_from, lost_to = self.link_lost_between
        while (t := self._reports * TELEMETRY_S) <= self.now + 1e-12:
            if not lost_from <= t < lost_to:
                feed(self.buffer, t)
            self._reports += 1
        if self.now >= self.end_s:
            self.ended.set()
        await asyncio.sleep(0)


class QualityRadio:
    """The simulated radio with a detection quality: 0, 1, 2, 0, 1, 2, ... by read; every
    ``slow``-th read takes 0.1 s of the fake clock."""

    knows_truth = True

    def __init__(self, time: FakeTime, slow: int = 0,
                 failing: range = range(0)) -> None:
        self._inner = SimulatedRadio(RadioContext(channel=CHANNEL, target_enu_m=TARGET, seed=1))
        self._time = time
        self._slow = slow
        self._failing = failing
        self.reads = 0

    async def read(self, position_enu_m: tuple[float, float, float], samples: int,
                   dwell_s: float) -> RadioReading:
        self.reads += 1
        if self._slow and self.reads % self._slow == 0:
            await self._time.sleep(0.1)
        if self.reads in self._failing:
            raise OSError("USB transfer failed")
        r = await self._inner.read(position_enu_m, samples, dwell_s)
        return RadioReading(rssi_dbm=r.rssi_dbm, samples=r.samples,
                            quality=float((self.reads - 1) % 3))

    async def close(self) -> None:
        await self._inner.close()


def settings(**overrides: float | None) -> SamplingSettings:
    values: dict = {"rate_hz": 30.0, "samples": 1, "dwell_s": 0.0, "read_timeout_s": 5.0,
                    "min_quality": None, "bin_m": 5.0, "pairing_wait_s": 0.5,
                    "max_extrapolation_s": 0.5, "max_position_age_s": 1.0, **overrides}
    return SamplingSettings(**values)


async def sample(tmp_path: Path, duration_s: float, slow: int = 0,
                 lost: tuple[float, float] | None = None, failing: range = range(0),
                 events: list[tuple[str, dict]] | None = None,
                 **overrides: float | None) -> tuple[list[SampledBin], Path, Sampler]:
    """Fly the straight line for ``duration_s`` of fake time while the reader samples."""
    buffer = PositionBuffer(capacity=64, max_extrapolation_s=0.5)
    fake = FakeTime(buffer)
    if lost is not None:
        fake.link_lost_between = lost
    await fake.sleep(0.2)  # three reports before the reader starts
    bins: list[SampledBin] = []
    events = [] if events is None else events
    path = tmp_path / "flight.jsonl"
    with FieldLogWriter(path, {"tool_version": "test"}) as writer:
        sampler = Sampler(radio=QualityRadio(fake, slow, failing),
                          settings=settings(**overrides),
                          buffer=buffer, channel=CHANNEL, truth_enu_m=np.asarray(TARGET),
                          write=writer.write, emit=bins.append,
                          event=lambda name, **d: events.append((name, d)),
                          clock=fake.clock, sleep=fake.sleep)
        sampler.start()
        task = asyncio.create_task(sampler.run())
        fake.end_s = duration_s
        await fake.ended.wait()
        sampler.stop()
        task.cancel()
        with pytest.raises(asyncio.CancelledError):
            await task
    assert [name for name, _ in events if name.startswith("sampling")] == [
        "sampling_started", "sampling_stopped"]
    return bins, path, sampler


async def test_every_reading_is_paired_with_the_position_at_its_time(tmp_path: Path) -> None:
    _, path, sampler = await sample(tmp_path, 3.0)
    readings = read_field_log(path).readings
    assert len(readings) == sampler.readings
    assert abs(len(readings) - 2.8 * 30.0) <= 2
    assert sampler.skipped_slots == 0
    for r in readings:
        assert (r.east_m, r.north_m, r.up_m) == pytest.approx(truth_at(r.t_mono_s), abs=1e-9)
        assert r.position_age_s <= TELEMETRY_S / 2 + 1e-9
        # no shadowing: the range the radio saw is the distance from the logged position
        assert r.range_m == pytest.approx(r.true_range_m, rel=1e-9)
        # the travel is counted in steps of at least TRAVEL_STEP_M: behind by at most one
        # and a reading's step
        flown_m = SPEED_M_S * (r.t_mono_s - readings[0].t_mono_s)
        assert flown_m - TRAVEL_STEP_M - SPEED_M_S / 30.0 < r.flight_distance_m <= flown_m + 1e-9
    times = [r.t_mono_s for r in readings]
    assert np.diff(times) == pytest.approx(1 / 30.0)


async def test_bins_are_the_whole_log_binning_of_the_kept_readings(tmp_path: Path) -> None:
    bins, path, _ = await sample(tmp_path, 3.15, min_quality=1.0)
    readings = read_field_log(path).readings
    assert [r.kept for r in readings] == [r.quality is not None and r.quality >= 1.0
                                          for r in readings]
    assert sum(not r.kept for r in readings) == pytest.approx(len(readings) / 3, abs=1)
    positions = [(r.east_m, r.north_m, r.up_m) for r in readings]
    ranges = [r.range_m if r.kept else math.nan for r in readings]
    whole = bin_by_travel(positions, ranges, 5.0)
    assert len(bins) == len(whole.ranges_m) == 6  # 29.5 m of travel in 5 m bins
    np.testing.assert_allclose([b.position_enu_m for b in bins], whole.positions_enu_m)
    np.testing.assert_allclose([b.range_m for b in bins], whole.ranges_m)
    assert [b.readings for b in bins] == whole.readings.tolist()
    for k, b in enumerate(bins):
        members = [r for r, m in zip(readings, whole.member, strict=True)
                   if m == whole.index[k] and r.kept]
        # the dB mean and the geometric mean range are one mean (eq. 1 is linear in log d)
        assert b.rssi_dbm == pytest.approx(np.mean([r.rssi_dbm for r in members]))
        assert b.range_m == pytest.approx(float(CHANNEL.distance_m(b.rssi_dbm)))
        assert b.t_mono_s == pytest.approx(np.mean([r.t_mono_s for r in members]))
        assert b.flight_distance_m == pytest.approx(members[-1].flight_distance_m)


async def test_late_reads_skip_their_slots_instead_of_bursting(tmp_path: Path) -> None:
    _, path, sampler = await sample(tmp_path, 3.0, slow=5)  # every 5th read takes 0.1 s
    readings = read_field_log(path).readings
    assert sampler.skipped_slots > 0
    assert abs(len(readings) + sampler.skipped_slots - 2.8 * 30.0) <= 3
    assert min(np.diff([r.t_mono_s for r in readings])) >= 1 / 30.0 - 1e-9


async def test_without_telemetry_positions_age_and_stale_readings_are_not_kept(
        tmp_path: Path) -> None:
    # no report after 1.0 s until 2.6 s: the reader extrapolates 0.5 s, then holds, and waits
    # no more than its pairing bound
    _, path, _ = await sample(tmp_path, 3.0, lost=(1.05, 2.55))
    readings = read_field_log(path).readings
    in_gap = [r for r in readings if 1.0 < r.t_mono_s < 2.6]
    assert max(r.position_age_s for r in in_gap) > 1.0
    for r in readings:
        assert r.kept == (r.position_age_s <= 1.0)
        if r.position_age_s > 0.55:
            # paired after waiting 0.5 s: extrapolated at most 0.5 s past the last report
            assert r.east_m == pytest.approx(SPEED_M_S * 1.5, abs=1e-6)
    assert any(not r.kept for r in in_gap)


def test_the_rate_follows_the_time_scale_up_to_its_cap() -> None:
    radio = Radio(sample_rate_hz=30.0)
    field = SamplingSettings.for_flight(radio, 10.0, 1.0)
    assert (field.rate_hz, field.pairing_wait_s) == (30.0, 0.5)
    stub = SamplingSettings.for_flight(radio, 10.0, 5.0)
    assert stub.rate_hz == 150.0
    assert stub.max_position_age_s == pytest.approx(0.2)
    assert SamplingSettings.for_flight(radio, 10.0, 20.0).rate_hz == MAX_WALL_RATE_HZ


async def test_a_run_of_failed_reads_is_one_event_and_its_recovery_another(
        tmp_path: Path) -> None:
    events: list[tuple[str, dict]] = []
    _, path, sampler = await sample(tmp_path, 2.0, failing=range(20, 30), events=events)
    radio = [(name, detail) for name, detail in events if name.startswith("radio")]
    assert radio == [("radio_error", {"error": "OSError: USB transfer failed"}),
                     ("radio_recovered", {"failed_reads": 10})]
    assert len(read_field_log(path).readings) == sampler.readings == sampler.kept
    assert abs(sampler.readings + 10 - 1.8 * 30.0) <= 2
