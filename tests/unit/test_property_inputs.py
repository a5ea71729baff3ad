"""Hostile and broken input, property-based (Hypothesis): any mission YAML gives a mission or
one ConfigError line; any byte damage to a field log loses only the damaged lines' records;
damaged readings CSVs, ULogs, tlogs and DataFlash logs give records or one CompanionError line,
never another exception."""

from __future__ import annotations

import copy
import json
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar

import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from test_analysis_import import ORIGIN, geodetic, write_bin, write_csv, write_tlog, write_ulog

from companion.analysis.importers import import_log
from companion.config import load_mission
from companion.errors import CompanionError, ConfigError, FieldLogError
from companion.fieldlog import (
    Estimate,
    Event,
    FieldLogWriter,
    Measurement,
    Reading,
    read_field_log,
)
from companion.geo import GeoOrigin

T = TypeVar("T")
REPO = Path(__file__).resolve().parents[2]
PAPER = yaml.safe_load((REPO / "missions" / "paper.yaml").read_text())
MISSION = load_mission(REPO / "missions" / "paper.yaml")
REALISTIC = yaml.safe_load((REPO / "missions" / "realistic.yaml").read_text())
# derandomized: CI tries the same 150 examples every run (no flaky verdicts); explore new ones
# with `pytest --hypothesis-seed=N` (twenty seeds were run when these were written)
EXAMPLES = settings(max_examples=150, deadline=None, derandomize=True, database=None,
                    suppress_health_check=[HealthCheck.function_scoped_fixture,
                                           HealthCheck.too_slow])

scalars = (st.none() | st.booleans() | st.integers(-10**12, 10**12)
           | st.floats(allow_nan=True, allow_infinity=True) | st.text(max_size=12))
values = st.recursive(scalars, lambda inner: st.lists(inner, max_size=4)
                      | st.dictionaries(st.text(max_size=8), inner, max_size=4), max_leaves=12)


def _paths(node: Any, prefix: tuple[Any, ...] = ()) -> list[tuple[Any, ...]]:
    """Every key path of a nested mapping/list (the node itself included)."""
    out = [prefix]
    if isinstance(node, dict):
        for k, v in node.items():
            out += _paths(v, (*prefix, k))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            out += _paths(v, (*prefix, i))
    return out


@st.composite
def mutated_missions(draw: st.DrawFn) -> Any:
    """A shipped mission with one to three of its values replaced, keys deleted or added."""
    data = copy.deepcopy(draw(st.sampled_from([PAPER, REALISTIC])))
    for _ in range(draw(st.integers(1, 3))):
        paths = [p for p in _paths(data) if p]
        if not paths:
            break
        path = draw(st.sampled_from(paths))
        parent = data
        for key in path[:-1]:
            parent = parent[key]
        action = draw(st.sampled_from(["replace", "delete", "add"]))
        if action == "replace":
            parent[path[-1]] = draw(values)
        elif action == "delete":
            del parent[path[-1]]
        elif isinstance(parent, dict):
            parent[draw(st.text(min_size=1, max_size=8))] = draw(values)
    return data


def outcome(call: Callable[[], T], expected: type[Exception]) -> tuple[T | None, str | None]:
    """``call()``'s result, or the message of the ``expected`` error it raised (any other
    exception fails the test)."""
    try:
        return call(), None
    except expected as e:
        return None, str(e)


def assert_one_line(error: str | None) -> None:
    assert error is not None
    assert "\n" not in error, error
    assert error.strip()


def _load_or_config_error(tmp_path: Path, text: str) -> None:
    path = tmp_path / "mission.yaml"
    path.write_text(text, encoding="utf-8")
    _, error = outcome(lambda: load_mission(path), ConfigError)
    if error is not None:
        assert_one_line(error)


@EXAMPLES
@given(mutated_missions())
def test_a_mutated_mission_is_a_mission_or_one_config_error_line(tmp_path: Path,
                                                                 data: Any) -> None:
    _load_or_config_error(tmp_path, yaml.safe_dump(data, allow_unicode=True))


@EXAMPLES
@given(values)
def test_any_yaml_document_is_a_mission_or_one_config_error_line(tmp_path: Path,
                                                                 data: Any) -> None:
    _load_or_config_error(tmp_path, yaml.safe_dump(data, allow_unicode=True))


@EXAMPLES
@given(st.text(max_size=300))
def test_any_text_is_a_mission_or_one_config_error_line(tmp_path: Path, text: str) -> None:
    _load_or_config_error(tmp_path, text)


def _write_log(path: Path) -> list[Any]:
    """A field log of every record kind (the real writer); its records in line order."""
    records: list[Any] = []
    with FieldLogWriter(path, {"mission": PAPER, "origin": {"lat_deg": 35.7275,
                                                            "lon_deg": -78.696,
                                                            "alt_m": 0.0}}) as log:
        for i in range(6):
            where = {"lat_deg": 35.7275 + 1e-5 * i, "lon_deg": -78.696, "alt_rel_m": 20.0,
                     "east_m": 30.0 * i, "north_m": 0.0, "up_m": 20.0}
            for k in range(3):
                records.append(Reading(t_mono_s=10.0 * i + k, **where, rssi_dbm=-60.0 - k,
                                       range_m=100.0 + k, position_age_s=0.05,
                                       flight_distance_m=30.0 * i + k, quality=0.9))
            records.append(Measurement(waypoint_index=i, t_mono_s=10.0 * i,
                                       t_utc="2026-12-15T14:00:00Z", **where,
                                       rssi_dbm=-60.0 - i, range_m=100.0 + i, samples=3,
                                       flight_distance_m=30.0 * i))
            records.append(Estimate(measurement_index=i, strategy="CUM", reference="DRL",
                                    primary=True, ok=True, held=False, no_fix=None,
                                    east_m=150.0, north_m=150.0 + i, up_m=0.0,
                                    lat_deg=35.7289, lon_deg=-78.6943, predicted_error_m=5.0))
            records.append(Event(name="waypoint_reached", t_mono_s=10.0 * i,
                                 t_utc="2026-12-15T14:00:00Z", detail={"index": i}))
        log.write_all(records)
    return records


@pytest.fixture(scope="module")
def pristine(tmp_path_factory: pytest.TempPathFactory) -> tuple[Pristine, list[Any]]:
    path = tmp_path_factory.mktemp("log") / "flight.jsonl"
    records = _write_log(path)
    return Pristine(path.read_bytes()), records


@st.composite
def damage(draw: st.DrawFn, size: int) -> tuple[bytes | None, list[tuple[int, bytes]], int]:
    """Overwrites (offset, bytes) and a truncation length (``size`` = none)."""
    edits = draw(st.lists(st.tuples(st.integers(0, size - 1), st.binary(min_size=1, max_size=6)),
                          max_size=4))
    cut = draw(st.integers(size // 3, size) | st.just(size))
    return None, edits, cut


@EXAMPLES
@given(data=st.data())
def test_byte_damage_loses_only_the_damaged_records(tmp_path: Path, data: st.DataObject,
                                                    pristine: tuple[Pristine, list[Any]]) -> None:
    raw, records = pristine[0].raw, pristine[1]
    _, edits, cut = data.draw(damage(len(raw)))
    buf = bytearray(raw)
    touched = np.zeros(len(raw), dtype=bool)
    for offset, patch in edits:
        end = min(offset + len(patch), len(raw))
        buf[offset:end] = patch[:end - offset]
        touched[offset:end] = True
    touched[cut:] = True
    path = tmp_path / "damaged.jsonl"
    path.write_bytes(bytes(buf[:cut]))
    starts = [0] + [i + 1 for i, b in enumerate(raw) if b == ord("\n")][:-1]
    ends = [i + 1 for i, b in enumerate(raw) if b == ord("\n")]  # the newline included
    # a line survives when its bytes, its newline and the newline before it (which makes it a
    # line of its own) are untouched
    intact = [not touched[max(s - 1, 0):e].any() for s, e in zip(starts, ends, strict=True)]
    log, error = outcome(lambda: read_field_log(path), FieldLogError)
    if log is None:
        assert not intact[0], f"the header was intact: {error}"
        assert_one_line(error)
        return
    got = {"measurement": log.measurements, "estimate": log.estimates, "event": log.events,
           "reading": log.readings}
    kinds = {Measurement: "measurement", Estimate: "estimate", Event: "event",
             Reading: "reading"}
    for record, ok in zip(records, intact[1:], strict=True):
        if ok:
            assert record in got[kinds[type(record)]], record
    if all(intact):
        assert log.damaged_lines == 0


def _track() -> tuple[np.ndarray, np.ndarray]:
    t = 100.0 + 0.5 * np.arange(40)
    enu = np.column_stack([10.0 * np.arange(40), np.zeros(40), np.full(40, 20.0)])
    return t, geodetic(enu)


class Pristine:
    """An undamaged file's bytes (a short repr, so a failing example prints legibly)."""

    def __init__(self, raw: bytes, rssi: Path | None = None) -> None:
        self.raw, self.rssi = raw, rssi

    def __repr__(self) -> str:
        return f"Pristine({len(self.raw)} bytes)"


@pytest.fixture(scope="module")
def autopilot_logs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Pristine]:
    """A ULog, tlog and DataFlash log of one track, and the RSSI CSV that joins them."""
    folder = tmp_path_factory.mktemp("ap")
    t, geo = _track()
    rssi = write_csv(folder / "rssi.csv", ["time", "rssi_dbm"],
                     [[float(x), -60.0] for x in t[::4]])
    logs = {".ulg": write_ulog(folder / "a.ulg", t, geo),
            ".tlog": write_tlog(folder / "a.tlog", t + 1.7e9, geo),
            ".bin": write_bin(folder / "a.bin", t, geo)}
    return {suffix: Pristine(p.read_bytes(), rssi) for suffix, p in logs.items()}


def _damaged(raw: bytes, data: st.DataObject) -> bytes:
    _, edits, cut = data.draw(damage(len(raw)))
    buf = bytearray(raw)
    for offset, patch in edits:
        end = min(offset + len(patch), len(buf))
        buf[offset:end] = patch[:end - offset]
    return bytes(buf[:cut])


@EXAMPLES
@pytest.mark.parametrize("suffix", [".ulg", ".tlog", ".bin"])
@given(data=st.data())
def test_a_damaged_autopilot_log_gives_records_or_one_error_line(
        tmp_path: Path, suffix: str, data: st.DataObject,
        autopilot_logs: dict[str, Pristine]) -> None:
    pristine = autopilot_logs[suffix]
    path = tmp_path / f"damaged{suffix}"
    path.write_bytes(_damaged(pristine.raw, data))
    log, error = outcome(lambda: import_log(path, MISSION, ORIGIN, pristine.rssi),
                         CompanionError)
    if log is None:
        assert_one_line(error)
        return
    assert all(np.isfinite(m.rssi_dbm) for m in log.measurements)


@pytest.fixture(scope="module")
def readings_csv(tmp_path_factory: pytest.TempPathFactory) -> Pristine:
    folder = tmp_path_factory.mktemp("csv")
    t, geo = _track()
    rows = [[float(ti), lat, lon, alt, -60.0 - i % 7, 0.8]
            for i, (ti, (lat, lon, alt)) in enumerate(zip(t, geo, strict=True))]
    path = write_csv(folder / "flight.csv", ["time", "lat", "lon", "alt", "rssi_db", "quality"],
                     rows)
    return Pristine(path.read_bytes())


@EXAMPLES
@given(data=st.data(), with_mission=st.booleans())
def test_a_damaged_readings_csv_gives_records_or_one_error_line(
        tmp_path: Path, data: st.DataObject, with_mission: bool, readings_csv: Pristine
) -> None:
    path = tmp_path / "damaged.csv"
    path.write_bytes(_damaged(readings_csv.raw, data))
    origin = GeoOrigin(lat_deg=ORIGIN.lat_deg, lon_deg=ORIGIN.lon_deg, alt_m=ORIGIN.alt_m)
    log, error = outcome(lambda: import_log(path, MISSION if with_mission else None,
                                            origin if with_mission else None, min_quality=0.5),
                         CompanionError)
    if log is None:
        assert_one_line(error)
        return
    assert log.measurements or log.readings


def test_the_damage_strategy_keeps_a_pristine_log_whole(tmp_path: Path,
                                                        pristine: tuple[Pristine, list[Any]]
                                                        ) -> None:
    """The oracle above is not vacuous: an undamaged copy reads back every record."""
    raw, records = pristine[0].raw, pristine[1]
    path = tmp_path / "copy.jsonl"
    path.write_bytes(raw)
    log = read_field_log(path)
    assert log.damaged_lines == 0
    assert len(log.measurements) + len(log.estimates) + len(log.events) + len(log.readings) \
        == len(records)
    assert json.loads(raw.split(b"\n")[0])["kind"] == "header"
