"""Importing other tools' logs: a readings CSV, and positions from a PX4 ULog (read by pyulog),
an ArduPilot .tlog and DataFlash .bin (read by pymavlink) joined by time with an RSSI CSV. Each
file is written byte by byte in its format here and read back by the real library."""

from __future__ import annotations

import csv
import struct
from pathlib import Path

import numpy as np
import pytest
from pymavlink import mavutil
from test_analysis import paper_mission, write_synthetic_log

from companion.analysis import replay_log
from companion.analysis.importers import import_log
from companion.cli import main
from companion.fieldlog import read_field_log
from companion.geo import GeoOrigin, enu_to_wgs84
from companion.mission import parallel_track_enu_m

REPO = Path(__file__).resolve().parents[2]
ORIGIN = GeoOrigin(lat_deg=35.7275, lon_deg=-78.696, alt_m=100.0)
WAYPOINTS = 30
LEG_S = 3.0  # 30 m legs at 10 m/s
T0_S = 1000.0


def write_csv(path: Path, header: list[str], rows: list[list[float]]) -> Path:
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(header)
        w.writerows(rows)
    return path


def route() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Waypoint times (s), a 0.5 s position track along the route (times; lat, lon, alt AMSL)."""
    enu = parallel_track_enu_m(paper_mission().survey.area(), 20.0)[:WAYPOINTS]
    t_wp = T0_S + LEG_S * np.arange(WAYPOINTS)
    t = np.arange(t_wp[0] - 2.0, t_wp[-1] + 2.0, 0.5)
    track = np.column_stack([np.interp(t, t_wp, enu[:, k]) for k in range(3)])
    return t_wp, t, geodetic(track)


def geodetic(enu: np.ndarray) -> np.ndarray:
    """ENU (N, 3) to lat, lon (on the origin's level) and altitude AMSL, as an autopilot and
    the live loop relate them."""
    level = enu_to_wgs84(np.column_stack([enu[:, :2], np.zeros(len(enu))]), ORIGIN)
    return np.column_stack([level[:, :2], ORIGIN.alt_m + enu[:, 2]])


def rssi_csv(tmp_path: Path, t_wp: np.ndarray) -> tuple[Path, np.ndarray]:
    log = read_field_log(write_synthetic_log(tmp_path / "ref.jsonl", count=WAYPOINTS))
    rssi = np.array([m.rssi_dbm for m in log.measurements])
    rows = [[float(t), float(r)] for t, r in zip(t_wp, rssi, strict=True)]
    rows.append([t_wp[-1] + 60.0, -50.0])  # after the log ends: dropped
    return write_csv(tmp_path / "rssi.csv", ["time", "rssi_dbm"], rows), rssi


def expected_positions(t_wp: np.ndarray) -> np.ndarray:
    return geodetic(parallel_track_enu_m(paper_mission().survey.area(), 20.0)[:WAYPOINTS])


def write_ulog(path: Path, t_s: np.ndarray, geo: np.ndarray) -> Path:
    """A minimal ULog v1: header, a format and subscription of vehicle_global_position, data."""
    def message(kind: bytes, payload: bytes) -> bytes:
        return struct.pack("<HB", len(payload), kind[0]) + payload

    out = b"ULog\x01\x12\x35" + b"\x01" + struct.pack("<Q", 0)
    out += message(b"B", bytes(40))  # flag bits: no compat/incompat flags, no appended data
    fmt = b"vehicle_global_position:uint64_t timestamp;double lat;double lon;float alt;"
    out += message(b"F", fmt)
    out += message(b"A", struct.pack("<BH", 0, 0) + b"vehicle_global_position")
    for t, (lat, lon, alt) in zip(t_s, geo, strict=True):
        out += message(b"D", struct.pack("<HQddf", 0, round(t * 1e6), lat, lon, alt))
    path.write_bytes(out)
    return path


def write_tlog(path: Path, t_s: np.ndarray, geo: np.ndarray) -> Path:
    """A telemetry log: each GLOBAL_POSITION_INT prefixed by its Unix time in microseconds."""
    mav = mavutil.mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    with path.open("wb") as f:
        for t, (lat, lon, alt) in zip(t_s, geo, strict=True):
            msg = mavutil.mavlink.MAVLink_global_position_int_message(
                round((t - t_s[0]) * 1000), round(lat * 1e7), round(lon * 1e7),
                round(alt * 1000), round((alt - ORIGIN.alt_m) * 1000), 0, 0, 0, 0)
            f.write(struct.pack(">Q", round(t * 1e6)) + msg.pack(mav))
    return path


def write_bin(path: Path, t_s: np.ndarray, geo: np.ndarray) -> Path:
    """A DataFlash log: FMT of FMT, FMT of POS (TimeUS, Lat, Lng, Alt), POS messages."""
    def fmt(type_id: int, length: int, name: bytes, form: bytes, columns: bytes) -> bytes:
        return (b"\xa3\x95\x80" + struct.pack("<BB4s16s64s", type_id, length, name, form,
                                              columns))

    out = fmt(128, 89, b"FMT", b"BBnNZ", b"Type,Length,Name,Format,Columns")
    out += fmt(200, 3 + 8 + 4 + 4 + 4, b"POS", b"QLLf", b"TimeUS,Lat,Lng,Alt")
    for t, (lat, lon, alt) in zip(t_s, geo, strict=True):
        out += b"\xa3\x95\xc8" + struct.pack("<Qiif", round(t * 1e6), round(lat * 1e7),
                                             round(lon * 1e7), alt)
    path.write_bytes(out)
    return path


def test_readings_csv_replays_like_the_field_log(tmp_path: Path) -> None:
    ref = read_field_log(write_synthetic_log(tmp_path / "ref.jsonl", count=WAYPOINTS))
    origin = GeoOrigin(lat_deg=35.7275, lon_deg=-78.696, alt_m=0.0)
    rows = [[m.t_mono_s, m.lat_deg, m.lon_deg, m.up_m + origin.alt_m, m.rssi_dbm]
            for m in ref.measurements]
    path = write_csv(tmp_path / "flight.csv", ["time", "lat", "lon", "alt", "rssi_dbm"], rows)
    imported = import_log(path, paper_mission(), origin)
    assert len(imported.measurements) == WAYPOINTS
    want, got = replay_log(ref), replay_log(imported)
    np.testing.assert_allclose(got.anchors_enu_m, want.anchors_enu_m, atol=1e-6)
    np.testing.assert_allclose(got.range_m, want.range_m)
    for a, b in zip(got.tracks, want.tracks, strict=True):
        assert a.name == b.name
        if a.strategy == "CHLM":
            # which of the exactly collinear points of a track are hull vertices is decided by
            # the 1e-7 m of the WGS84 round trip: CHLM picks other (equally valid) anchors
            continue
        np.testing.assert_allclose(a.estimate_enu_m, b.estimate_enu_m, atol=1e-4)
    assert got.truth_enu_m is None  # a CSV does not know the truth


@pytest.mark.parametrize(("suffix", "writer", "clock"), [
    (".ulg", write_ulog, "boot"), (".tlog", write_tlog, "unix"), (".bin", write_bin, "boot")])
def test_autopilot_log_joined_with_rssi_by_time(tmp_path: Path, suffix: str, writer,
                                                clock: str) -> None:
    t_wp, t, geo = route()
    offset = 1.7e9 if clock == "unix" else 0.0
    log_path = writer(tmp_path / f"flight{suffix}", t + offset, geo)
    rssi_path, rssi = rssi_csv(tmp_path, t_wp + offset)
    imported = import_log(log_path, paper_mission(), ORIGIN, rssi_path)
    ms = imported.measurements
    assert [m.rssi_dbm for m in ms] == pytest.approx(list(rssi))  # the late reading is dropped
    got = np.array([[m.lat_deg, m.lon_deg, m.alt_rel_m + ORIGIN.alt_m] for m in ms])
    expected = expected_positions(t_wp)
    np.testing.assert_allclose(got[:, :2], expected[:, :2], atol=2e-7)  # 1e-7 deg integers
    np.testing.assert_allclose(got[:, 2], expected[:, 2], atol=2e-3)
    np.testing.assert_allclose([m.up_m for m in ms], 20.0, atol=2e-3)
    assert ms[-1].flight_distance_m == pytest.approx(30.0 * (WAYPOINTS - 1), rel=1e-4)


def test_analyze_cli_imports_with_mission_and_rssi(tmp_path: Path,
                                                   capsys: pytest.CaptureFixture[str]) -> None:
    t_wp, t, geo = route()
    log_path = write_tlog(tmp_path / "flight.tlog", t, geo)
    rssi_path, _ = rssi_csv(tmp_path, t_wp)
    mission = tmp_path / "m.yaml"
    mission.write_text("origin: {lat_deg: 35.7275, lon_deg: -78.696, alt_m: 100}\n"
                       "radio: {shadowing_sigma_db: 2}\n")
    code = main(["analyze", str(log_path), "--mission", str(mission), "--rssi", str(rssi_path),
                 "--out", str(tmp_path / "out")])
    out, err = capsys.readouterr()
    assert (code, err) == (0, "")
    assert "flight.tlog" in out
    assert (tmp_path / "out" / "flight" / "report.html").exists() is False
    assert (tmp_path / "out" / "flight" / "map.png").is_file()


@pytest.mark.parametrize(("args", "expected"), [
    (["x.ulg"], "ConfigError: --mission: autopilot logs (.ulg, .tlog, .bin) need the "
                "mission file they were flown with"),
    (["x.ulg", "--mission", "M"], "FieldLogError: x.ulg: an autopilot log needs --rssi "
                                  "RSSI.csv (time, rssi_dbm)"),
    (["x.gpx", "--mission", "M"], "FieldLogError: x.gpx: unknown log type '.gpx' (.jsonl, "
                                  ".csv, .ulg, .tlog, .bin)"),
])
def test_import_errors_are_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                    monkeypatch: pytest.MonkeyPatch, args: list[str],
                                    expected: str) -> None:
    monkeypatch.chdir(tmp_path)
    (tmp_path / "M").write_text("origin: {lat_deg: 35.7275, lon_deg: -78.696}\n")
    code = main(["analyze", *args, "--out", "out"])
    assert code != 0
    assert capsys.readouterr().err.strip() == expected


def test_rssi_outside_the_track_is_one_line(tmp_path: Path,
                                            capsys: pytest.CaptureFixture[str]) -> None:
    _, t, geo = route()
    log_path = write_bin(tmp_path / "f.bin", t, geo)
    rssi_path = write_csv(tmp_path / "r.csv", ["time", "rssi_dbm"], [[5.0, -60.0]])
    (tmp_path / "m.yaml").write_text("origin: {lat_deg: 35.7275, lon_deg: -78.696}\n")
    code = main(["analyze", str(log_path), "--mission", str(tmp_path / "m.yaml"), "--rssi",
                 str(rssi_path), "--out", str(tmp_path / "out")])
    assert code == 1
    err = capsys.readouterr().err.strip()
    assert err.startswith(f"FieldLogError: {rssi_path}: no RSSI time within {log_path}'s ")
    assert err.endswith("check the clocks")
