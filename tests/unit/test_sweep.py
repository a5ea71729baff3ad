"""Sweeps on a real Dask LocalCluster (loopback): rows equal simulate per point, resume after an
interruption runs only the missing points, a failing point is reported while the rest finish,
and a point re-run alone reproduces its row."""

from __future__ import annotations

import csv
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from companion.errors import ConfigError
from companion.sweep.run import RESULTS, run_point, run_sweep
from companion.sweep.spec import load_sweep, point_mission, point_seed

REPO = Path(__file__).resolve().parents[2]


def _sweep_file(tmp_path: Path, sigmas: str, trials: int = 12, grid: int = 3) -> Path:
    path = tmp_path / "sweep.yaml"
    path.write_text(f"""
base: {REPO / "missions" / "paper.yaml"}
strategies: [CUM, CHLM, CLS]
references: [SRL, DRL]
overrides:
  simulation.trials: {trials}
  simulation.grid: {grid}
  simulation.targets: grid
axes:
  radio.shadowing_sigma_db: [{sigmas}]
  flight.altitude_m: [10, 30]
""")
    return path


def _rows(out: Path) -> list[dict[str, str]]:
    with (out / RESULTS).open(newline="") as f:
        return list(csv.DictReader(f))


def _same(row: dict[str, str], expected: dict) -> None:
    for key, value in expected.items():
        got = row[key]
        if value is None:
            assert got == ""
        elif isinstance(value, float):
            assert float(got) == pytest.approx(value, rel=1e-12, abs=1e-12), key
        else:
            assert got == str(value), key


def test_sweep_rows_equal_simulate_per_point(tmp_path: Path) -> None:
    sweep = load_sweep(_sweep_file(tmp_path, "0.5, 2"))
    outcome = run_sweep(sweep, tmp_path / "out", workers=2)
    assert (outcome.ran, outcome.failed) == (4, {})
    rows = _rows(tmp_path / "out")
    assert len(rows) == 4 * 3 * 2
    for point in sweep.points:
        mine = [r for r in rows if r["point_id"] == point.point_id]
        direct = run_point(point_mission(sweep, point), sweep.strategies, sweep.references)
        assert len(mine) == len(direct)
        for row, expected in zip(mine, direct, strict=True):
            _same(row, expected)


def test_seed_depends_on_the_point_not_its_position() -> None:
    assert point_seed(1, {"a": 1, "b": 2}) == point_seed(1, {"b": 2, "a": 1})
    assert point_seed(1, {"a": 1}) != point_seed(1, {"a": 2})
    assert point_seed(1, {"a": 1}) != point_seed(2, {"a": 1})


def test_failing_point_is_reported_and_the_rest_complete(tmp_path: Path) -> None:
    sweep = load_sweep(_sweep_file(tmp_path, "-1, 1"))
    outcome = run_sweep(sweep, tmp_path / "out", workers=1)
    assert outcome.ran == 2
    assert len(outcome.failed) == 2
    assert all("radio.shadowing_sigma_db: must be >= 0" in e for e in outcome.failed.values())
    failures = (tmp_path / "out" / "failures.csv").read_text()
    assert '""radio.shadowing_sigma_db"":-1' in failures
    assert {r["radio.shadowing_sigma_db"] for r in _rows(tmp_path / "out")} == {"1"}


def test_refuses_to_overwrite_without_resume(tmp_path: Path) -> None:
    sweep = load_sweep(_sweep_file(tmp_path, "1"))
    (tmp_path / "out").mkdir()
    (tmp_path / "out" / RESULTS).write_text("point_id\n")
    with pytest.raises(Exception, match="use --resume"):
        run_sweep(sweep, tmp_path / "out", workers=1)


def test_bad_sweep_files(tmp_path: Path) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text("base: nowhere.yaml\naxes: {radio.shadowing_sigma_db: [1]}\n")
    with pytest.raises(ConfigError, match="cannot read the mission file"):
        load_sweep(bad)
    bad.write_text(f"base: {REPO / 'missions' / 'paper.yaml'}\naxes: {{}}\nmystery: 1\n")
    with pytest.raises(ConfigError, match=r"sweep\.mystery: unknown key"):
        load_sweep(bad)
    bad.write_text(f"base: {REPO / 'missions' / 'paper.yaml'}\naxes: {{flight.altitude_m: 3}}\n")
    with pytest.raises(ConfigError, match=r"sweep\.axes\.flight\.altitude_m: must be a non-empty"):
        load_sweep(bad)


def test_interrupted_sweep_resumes_only_the_missing_points(tmp_path: Path) -> None:
    path = _sweep_file(tmp_path, "0.25, 0.5, 1, 2", trials=150, grid=5)
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "companion.cli", "sweep", str(path), "--out", str(out),
           "--workers", "1"]
    with subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.DEVNULL,
                          stderr=subprocess.PIPE, text=True) as proc:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            done = len({r["point_id"] for r in _rows(out)}) if (out / RESULTS).exists() else 0
            if done >= 2:
                break
            assert proc.poll() is None
            time.sleep(0.2)
        proc.send_signal(signal.SIGINT)
        proc.communicate(timeout=60)
    before = {r["point_id"] for r in _rows(out)}
    assert 2 <= len(before) < 8
    resumed = subprocess.run([*cmd, "--resume"], cwd=REPO, capture_output=True, text=True,
                             timeout=300)
    assert resumed.returncode == 0, resumed.stderr
    assert f"{8 - len(before)} run, {len(before)} already done, 0 failed" in resumed.stdout
    rows = _rows(out)
    ids = [r["point_id"] for r in rows]
    assert len(set(ids)) == 8
    assert len(rows) == 8 * 3 * 2  # no point twice
