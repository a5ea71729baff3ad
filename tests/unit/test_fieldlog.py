"""Field log: round trip, tolerant reading, and a writer killed with SIGKILL mid-flight."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from companion.errors import FieldLogError
from companion.fieldlog import (
    SCHEMA_VERSION,
    Estimate,
    Event,
    FieldLogWriter,
    Measurement,
    Reading,
    read_field_log,
)


def _measurement(i: int) -> Measurement:
    return Measurement(waypoint_index=i, t_mono_s=1.5 * i, t_utc="2026-12-13T03:00:00Z",
                       lat_deg=35.7, lon_deg=-78.7, alt_rel_m=20.0, east_m=30.0 * i, north_m=0,
                       up_m=20, rssi_dbm=-60.5, range_m=float("nan"), samples=4,
                       flight_distance_m=30.0 * i, true_range_m=None)


def _reading(i: int) -> Reading:
    return Reading(t_mono_s=0.01 * i, lat_deg=35.7, lon_deg=-78.7, alt_rel_m=20.0,
                   east_m=0.1 * i, north_m=0.0, up_m=20.0, rssi_dbm=-60.0, range_m=50.0,
                   position_age_s=0.002, flight_distance_m=0.1 * i, quality=3.0)


def test_round_trip(tmp_path: Path) -> None:
    path = tmp_path / "flight.jsonl"
    est = Estimate(measurement_index=0, strategy="CUM", reference="DRL", primary=True, ok=False,
                   held=False, no_fix="COLLINEAR", east_m=None, north_m=None, up_m=None,
                   lat_deg=None, lon_deg=None)
    with FieldLogWriter(path, {"tool_version": "0.1.0", "mission": {"name": "t"}}) as log:
        log.write(_measurement(0))
        log.write(est)
        log.write(Event(name="armed", t_mono_s=0.1, t_utc="x", detail={"mode": "MISSION"}))
    got = read_field_log(path)
    assert got.header["schema_version"] == SCHEMA_VERSION
    assert got.measurements[0].range_m is None  # NaN is stored as null
    assert got.measurements[0].rssi_dbm == -60.5
    assert got.estimates == [est]
    assert got.events[0].detail == {"mode": "MISSION"}
    assert got.damaged_lines == 0


def test_writer_refuses_to_overwrite(tmp_path: Path) -> None:
    path = tmp_path / "flight.jsonl"
    FieldLogWriter(path, {}).close()
    with pytest.raises(FileExistsError):
        FieldLogWriter(path, {})


def test_damaged_lines_are_skipped_and_counted(tmp_path: Path) -> None:
    path = tmp_path / "flight.jsonl"
    with FieldLogWriter(path, {}) as log:
        log.write(_measurement(0))
    with path.open("a") as f:
        f.write("{not json\n")
        f.write(json.dumps({"kind": "measurement", "bogus": 1}) + "\n")
        f.write(json.dumps({"kind": "mystery"}) + "\n")
        f.write('{"kind": "event", "name": "half')  # truncated by a kill
    got = read_field_log(path)
    assert len(got.measurements) == 1
    assert got.damaged_lines == 4
    assert got.damaged_line_numbers == (3, 4, 5, 6)


def test_unknown_schema_and_missing_header(tmp_path: Path) -> None:
    bad = tmp_path / "v9.jsonl"
    bad.write_text(json.dumps({"kind": "header", "schema_version": 9}) + "\n")
    with pytest.raises(FieldLogError, match="schema_version 9 is not supported"):
        read_field_log(bad)
    empty = tmp_path / "empty.jsonl"
    empty.write_text("")
    with pytest.raises(FieldLogError, match="no header"):
        read_field_log(empty)
    with pytest.raises(FieldLogError, match="cannot read"):
        read_field_log(tmp_path / "missing.jsonl")


WRITER = """
import sys, itertools
from companion.fieldlog import FieldLogWriter, Event
with FieldLogWriter(sys.argv[1], {"tool_version": "test"}) as log:
    for i in itertools.count():
        detail = {"i": i, "pad": "x" * 500}
        log.write(Event(name="tick", t_mono_s=float(i), t_utc="x", detail=detail))
        if i == 20:
            print("ready", flush=True)
"""


def test_sigkill_mid_flight_leaves_a_readable_log(tmp_path: Path) -> None:
    path = tmp_path / "killed.jsonl"
    with subprocess.Popen([sys.executable, "-c", WRITER, str(path)], stdout=subprocess.PIPE,
                          text=True) as proc:
        assert proc.stdout is not None
        assert proc.stdout.readline().strip() == "ready"
        time.sleep(0.05)
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
    got = read_field_log(path)
    assert len(got.events) >= 21
    assert [e.detail["i"] for e in got.events] == list(range(len(got.events)))
    assert got.damaged_lines <= 1  # at most the line being written when killed


def test_readings_are_flushed_at_once_and_fsynced_in_batches(tmp_path: Path) -> None:
    path = tmp_path / "flight.jsonl"
    now = [0.0]
    with FieldLogWriter(path, {}, reading_sync_s=0.2, clock=lambda: now[0]) as log:
        log.write(_reading(0))
        assert log.unsynced
        assert read_field_log(path).readings == [_reading(0)]  # on disk for any reader
        now[0] = 0.1
        log.write(_reading(1))
        assert log.unsynced
        now[0] = 0.25  # the batch is due
        log.write(_reading(2))
        assert not log.unsynced
        now[0] = 0.3
        log.write(_reading(3))
        assert log.unsynced
        log.write(_measurement(0))  # any other record syncs everything before it
        assert not log.unsynced
        log.write(_reading(4))
    assert len(read_field_log(path).readings) == 5


READING_WRITER = """
import sys, itertools
from companion.fieldlog import FieldLogWriter, Reading
with FieldLogWriter(sys.argv[1], {"tool_version": "test"}) as log:
    for i in itertools.count():
        log.write(Reading(t_mono_s=float(i), lat_deg=35.7, lon_deg=-78.7, alt_rel_m=20.0,
                          east_m=float(i), north_m=0.0, up_m=20.0, rssi_dbm=-60.0,
                          range_m=50.0, position_age_s=0.0, flight_distance_m=float(i)))
        if i == 200:
            print("ready", flush=True)
"""


def test_readings_killed_mid_stream_leave_a_readable_log(tmp_path: Path) -> None:
    path = tmp_path / "killed.jsonl"
    with subprocess.Popen([sys.executable, "-c", READING_WRITER, str(path)],
                          stdout=subprocess.PIPE, text=True) as proc:
        assert proc.stdout is not None
        assert proc.stdout.readline().strip() == "ready"
        time.sleep(0.05)
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
    got = read_field_log(path)
    assert len(got.readings) >= 201
    assert [r.t_mono_s for r in got.readings] == list(range(len(got.readings)))
    assert got.damaged_lines <= 1
