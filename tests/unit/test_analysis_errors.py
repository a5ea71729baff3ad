"""Bad input to `companion analyze`: one line `TypeName: message`, a non-zero exit code, and the
valid part (of a log, or of the logs given) still analysed."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from test_analysis import write_synthetic_log

from companion.cli import main
from companion.fieldlog import FieldLogWriter


def analyze(capsys: pytest.CaptureFixture[str], *args: str | Path) -> tuple[int, str, str]:
    code = main(["analyze", *map(str, args)])
    out, err = capsys.readouterr()
    return code, out, err


def test_a_corrupted_line_is_reported_and_skipped(tmp_path: Path,
                                                  capsys: pytest.CaptureFixture[str]) -> None:
    path = write_synthetic_log(tmp_path / "flight.jsonl", count=40)
    lines = path.read_text().splitlines(keepends=True)
    lines[11] = lines[11][:30] + "\x00garbage\n"  # measurement of waypoint 10 (line 12)
    path.write_text("".join(lines) + lines[20][:25])  # and a truncated last line (line 42)
    code, out, err = analyze(capsys, path, "--out", tmp_path / "out")
    assert code == 1
    assert err.strip().splitlines() == [
        f"FieldLogError: {path}: 2 damaged lines skipped (line 12, 42)"]
    assert "CUM      DRL*" in out  # the valid part is analysed
    geo = json.loads((tmp_path / "out" / "flight" / "flight.geojson").read_text())
    indices = [f["properties"]["waypoint_index"] for f in geo["features"]
               if f["properties"]["kind"] == "measurement"]
    assert indices == [i for i in range(40) if i != 10]
    assert "2 damaged lines skipped (line 12, 42)" in (tmp_path / "out" / "report.html").read_text()


def _header_only(path: Path) -> Path:
    with FieldLogWriter(path, {"mission": {"origin": {"lat_deg": 1.0, "lon_deg": 2.0}}}):
        pass
    return path


@pytest.mark.parametrize(("make", "message"), [
    (lambda p: p, "cannot read the field log (No such file or directory)"),
    (lambda p: p.write_text("") or p, "the log is empty (0 bytes)"),
    (lambda p: p.write_text('{"kind":"header","schema_version":99}\n') or p,
     "schema_version 99 is not supported (this companion reads version 1)"),
    (lambda p: p.write_text("not json\n") or p, "not a field log (no header line)"),
    (_header_only, "no measurements to analyse (0 damaged lines)"),
])
def test_unusable_logs_are_one_line_and_the_others_still_analysed(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], make, message: str) -> None:
    bad = tmp_path / "bad.jsonl"
    make(bad)
    good = write_synthetic_log(tmp_path / "good.jsonl", count=30)
    code, out, err = analyze(capsys, bad, good, "--out", tmp_path / "out")
    assert code == 1
    assert err.strip().splitlines() == [f"FieldLogError: {bad}: {message}"]
    assert "good.jsonl" in out
    assert (tmp_path / "out" / "good" / "map.png").is_file()
    assert not (tmp_path / "out" / "bad").exists()


def test_an_intact_log_exits_0(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, out, err = analyze(capsys, write_synthetic_log(tmp_path / "ok.jsonl", count=30),
                             "--out", tmp_path / "out")
    assert (code, err) == (0, "")
    assert "path loss fit PL0" in out
    assert (tmp_path / "out" / "report.html").is_file()
