"""Continuous sampling in `companion fly`: the real MAVSDK library flying sitl_stub (a child
process) over loopback UDP, the radio read along the whole path, every reading logged with its
interpolated position, bins of travel as the measurements, and the log read by `analyze`."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import yaml
from sitl_helpers import records_before
from test_companion_fly import fly_stub, paper_mission

from companion.analysis.pipeline import analyze_logs
from companion.cli import main
from companion.config import Mission
from companion.fieldlog import FieldLog, read_field_log
from companion.flight.runner import radio_for
from companion.flight.sampler import MAX_POSITION_AGE_S
from companion.localization import REFERENCES, STRATEGIES
from companion.localization.binning import bin_by_travel
from companion.radio import RadioReading

pytestmark = pytest.mark.sitl

SPEEDUP = 10.0
RATE_HZ = 10.0  # readings per vehicle second: 100 per companion second at SPEEDUP
BIN_M = 10.0
TELEMETRY_PERIOD_S = 1.0 / min(10.0 * SPEEDUP, 250.0)  # the stub's 10 Hz position stream


def sampling_mission(**overrides: object) -> Mission:
    """A 90 x 60 m survey (12 waypoints, 330 m) sampled continuously, without shadowing."""
    return paper_mission(**{"survey.width_m": 90.0, "survey.height_m": 60.0,
                            "radio.simulated_target_enu_m": (40.0, 25.0, 0.0),
                            "radio.shadowing_sigma_db": 0.0,
                            "radio.sample_rate_hz": RATE_HZ, "localization.bin_m": BIN_M,
                            **overrides})


def check_sampled_log(log: FieldLog, path: Path) -> None:
    """What every continuously sampled flight log must hold."""
    assert log.damaged_lines == 0
    readings = log.readings
    (started,) = [e for e in log.events if e.name == "sampling_started"]
    (stopped,) = [e for e in log.events if e.name == "sampling_stopped"]
    assert started.detail["rate_hz"] == RATE_HZ * SPEEDUP  # paced to the vehicle's clock
    # readings ~ rate x duration: every read slot is a reading or counted as skipped
    span_s = readings[-1].t_mono_s - readings[0].t_mono_s
    slots = stopped.detail["readings"] + stopped.detail["skipped_slots"]
    assert slots == pytest.approx(RATE_HZ * SPEEDUP * span_s, abs=3)
    assert len(readings) == stopped.detail["readings"] >= 0.4 * slots
    # paired with the telemetry of their moment: no older than its period as a rule, and
    # none kept whose position is older than the bound
    ages = np.array([r.position_age_s for r in readings])
    assert np.median(ages) <= TELEMETRY_PERIOD_S
    assert all(r.position_age_s <= MAX_POSITION_AGE_S / SPEEDUP for r in readings if r.kept)
    # no shadowing: the range the radio measured is the distance from the logged position,
    # up to the vehicle's motion between the read's start and its logged time
    offsets = [abs(r.range_m - r.true_range_m) for r in readings if r.range_m is not None]
    assert np.median(offsets) < 1.0
    assert all(abs(r.up_m - 20.0) < 3.0 for r in readings)
    # the measurements are the bins of the kept readings, as the whole log bins them
    positions = [(r.east_m, r.north_m, r.up_m) for r in readings]
    ranges = [r.range_m if r.kept and r.range_m is not None else np.nan for r in readings]
    bins = bin_by_travel(positions, ranges, BIN_M)
    ms = log.measurements
    assert len(ms) == len(bins.ranges_m) == stopped.detail["bins"]
    assert len(ms) >= 0.8 * 330 / BIN_M
    np.testing.assert_allclose([(m.east_m, m.north_m, m.up_m) for m in ms],
                               bins.positions_enu_m, atol=1e-9)
    np.testing.assert_allclose([m.range_m for m in ms], bins.ranges_m, rtol=1e-9)
    assert [m.samples for m in ms] == bins.readings.tolist()
    towards = [m.waypoint_index for m in ms]
    assert towards == sorted(towards)
    assert set(towards) <= set(range(12))
    assert np.all(np.diff([m.flight_distance_m for m in ms]) > 0)
    # each measurement is followed by every strategy's estimate of it, as a waypoint's is:
    # one group per measurement, in order, after it (later bins may come between: the
    # estimators run behind the measurements)
    kinds = [json.loads(line) for line in path.read_text().splitlines()[1:]]
    records = [(d["kind"], d.get("measurement_index")) for d in kinds
               if d["kind"] in ("measurement", "estimate")]
    per = len(STRATEGIES) * len(REFERENCES)
    estimated = [i for kind, i in records if kind == "estimate"]
    assert estimated == [i for i in range(len(ms)) for _ in range(per)]
    logged = [k for k, (kind, _) in enumerate(records) if kind == "measurement"]
    first_estimate = {i: records.index(("estimate", i)) for i in range(len(ms))}
    assert len(logged) == len(ms)
    assert all(logged[i] < first_estimate[i] for i in range(len(ms)))
    names = [e.name for e in log.events]
    assert names[-3:] == ["survey_complete", "result", "return_to_launch"]
    assert log.events[-3].detail["measurements"] == len(ms)
    assert "threshold_reached" in names
    assert names.index("sampling_stopped") < names.index("survey_complete")


def test_fly_sitl_stub_samples_continuously(tmp_path: Path,
                                            capsys: pytest.CaptureFixture[str]) -> None:
    mission_path = tmp_path / "mission.yaml"
    mission_path.write_text(yaml.safe_dump(sampling_mission().model_dump(mode="json")))
    log_path = tmp_path / "flight.jsonl"
    assert main(["fly", str(mission_path), "--sitl-stub", "--speedup", f"{SPEEDUP:g}",
                 "--log", str(log_path)]) == 0
    log = read_field_log(log_path)
    check_sampled_log(log, log_path)
    assert all(r.kept for r in log.readings if r.position_age_s <= 0.1 / SPEEDUP)
    out = capsys.readouterr().out.splitlines()
    # one line per bin, numbered as bins (with the waypoint flown towards), not as waypoints
    bins = [line for line in out if line.startswith("bin ")]
    assert [int(line.split()[1]) for line in bins] == list(range(1, len(log.measurements) + 1))
    assert all(" to wp " in line for line in bins)
    assert not any(line.startswith("wp ") for line in out)
    assert (f"measurements: {len(log.measurements)} bins of {len(log.readings)} readings over "
            "12 waypoints") in out
    # companion analyze replays the bins like waypoint measurements
    result = analyze_logs([log_path], tmp_path / "analyze")
    assert not result.problems
    primary = next(e for e in reversed(log.estimates) if e.primary)
    row = next(r for r in result.rows if r.primary)
    assert row.final_error_m == pytest.approx(primary.true_error_m, abs=1e-6)
    assert row.final_error_m < 5.0
    # and fits the channel to every kept reading, as a check of the mission's free space
    fit = result.analyses[0].replay.channel_fit
    assert fit is not None
    assert fit.readings == sum(r.kept for r in log.readings)
    assert fit.exponent == pytest.approx(2.0, abs=0.1)
    assert np.linalg.norm(fit.position_enu_m[:2] - [40.0, 25.0]) < 5.0


class GradedRadio:
    """The simulated radio behind a driver that grades its detections 0, 1, 2, 3, 0, ..."""

    knows_truth = True

    def __init__(self, mission: Mission) -> None:
        self._inner = radio_for(mission)
        self.reads = 0

    async def read(self, position_enu_m, samples, dwell_s):  # type: ignore[no-untyped-def]
        reading = await self._inner.read(position_enu_m, samples, dwell_s)
        self.reads += 1
        return RadioReading(rssi_dbm=reading.rssi_dbm, samples=samples,
                            quality=float(self.reads % 4))

    async def close(self) -> None:
        await self._inner.close()


async def test_readings_below_the_quality_gate_are_logged_and_not_used(tmp_path: Path) -> None:
    mission = sampling_mission(**{"radio.min_quality": 1.0})
    log_path = tmp_path / "flight.jsonl"
    summary = await fly_stub(mission, log_path, radio=GradedRadio(mission),
                             stub={"speedup": SPEEDUP}, time_scale=SPEEDUP)
    log = read_field_log(log_path)
    check_sampled_log(log, log_path)
    fresh = [r for r in log.readings if r.position_age_s <= MAX_POSITION_AGE_S / SPEEDUP]
    assert [r.kept for r in fresh] == [r.quality is not None and r.quality >= 1.0
                                       for r in fresh]
    dropped = sum(not r.kept for r in fresh)
    assert dropped == pytest.approx(len(fresh) / 4, abs=len(fresh) * 0.05)
    assert summary.readings == len(log.readings)
    assert summary.measurements == len(log.measurements)


def measurements_before(log_path: Path, event: str) -> int:
    """Measurements logged before the first ``event`` event."""
    return sum(r["kind"] == "measurement" for r in records_before(log_path, event))


async def test_bins_drive_the_active_search(tmp_path: Path) -> None:
    # the paper's survey: a bin's estimate re-plans to the pattern. The simulated radio's k-th
    # reading has the k-th shadowing draw and the count of readings depends on the machine's
    # load, so a flight may also fall back to the lawnmower: either is checked.
    mission = paper_mission(**{"radio.sample_rate_hz": RATE_HZ, "search.mode": "active",
                               "localization.bin_m": BIN_M})
    log_path = tmp_path / "flight.jsonl"
    await fly_stub(mission, log_path, stub={"speedup": 20}, time_scale=20.0)
    log = read_field_log(log_path)
    assert log.damaged_lines == 0
    names = [e.name for e in log.events]
    (replanned,) = [e for e in log.events if e.name == "search_replanned"]
    trigger = replanned.detail["measurement_index"]
    assert trigger < len(log.measurements) - 1
    fallback = [e.detail for e in log.events if e.name == "search_fallback"]
    # the bins logged before each change (the estimators decide behind the bins): the trigger's
    # and any closed while they decided
    replanned_at = measurements_before(log_path, "search_replanned")
    assert replanned_at > trigger
    last = measurements_before(log_path, "search_fallback") if fallback else len(
        log.measurements)
    assert last > replanned_at
    towards = [m.waypoint_index for m in log.measurements]
    assert max(towards[:replanned_at]) < 121  # on the lawnmower until the re-plan
    assert min(towards[replanned_at:last]) >= 121  # towards the pattern's waypoints
    if fallback:  # then towards the rest of the lawnmower
        rest = towards[last:]
        assert rest
        assert min(rest) >= fallback[0]["resume_waypoint_index"] > replanned.detail[
            "waypoint_index"]
        assert max(rest) < 121
    assert names.count("uploaded") == 3 if fallback else 2
    assert names[-3:] == ["survey_complete", "result", "return_to_launch"]
    assert log.events[-3].detail["search"] == ("fallback" if fallback else "pattern")
    final = next(e for e in reversed(log.estimates) if e.primary)
    assert final.true_error_m < mission.localization.threshold_m
