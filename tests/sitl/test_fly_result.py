"""`companion fly --sitl-stub` as a real process: its last line block is the result, the same
point as the field log's final primary estimate, in degrees and MGRS, and the same block as
the log's `result` event."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import mgrs
import pytest

from companion.fieldlog import read_field_log

pytestmark = pytest.mark.sitl

REPO = Path(__file__).resolve().parents[2]
HEAD = re.compile(r"^Emitter: (\d+\.\d{5}) ([NS]) (\d+\.\d{5}) ([EW]) \(([0-9A-Z ]+)\), "
                  r"95 %: ([\d.,]+) m, (.+)$")


def test_fly_ends_with_the_result(tmp_path: Path) -> None:
    log_path = tmp_path / "flight.jsonl"
    done = subprocess.run(
        [sys.executable, "-m", "companion.cli", "fly", "missions/paper.yaml", "--sitl-stub",
         "--speedup", "50", "--log", str(log_path)],
        cwd=REPO, capture_output=True, text=True, timeout=300, check=False)
    assert done.returncode == 0, done.stderr
    lines = done.stdout.strip().splitlines()
    # the steps before the first waypoint, in order, each once
    assert re.match(r"connecting to udpin://127\.0\.0\.1:\d+ \(up to 30 s\)$", lines[0])
    assert re.match(r"autopilot found: px4 on udpin://127\.0\.0\.1:\d+$", lines[1])
    assert lines[2:4] == ["mission uploaded and verified: 121 waypoints",
                          "armed; taking off and flying the survey"]
    assert lines[4].startswith("wp    1/121")
    match = HEAD.match(lines[-3])
    assert match, lines[-3:]
    lat = float(match[1]) * (1 if match[2] == "N" else -1)
    lon = float(match[3]) * (1 if match[4] == "E" else -1)
    log = read_field_log(log_path)
    # the first reading at the flight altitude, not during the climb (20 m, within 0.5 m)
    assert abs(log.measurements[0].up_m - 20.0) <= 0.5
    last = max(e.measurement_index for e in log.estimates)
    primary = next(e for e in log.estimates if e.primary and e.measurement_index == last)
    assert primary.lat_deg is not None
    assert primary.lon_deg is not None
    assert (lat, lon) == (round(primary.lat_deg, 5), round(primary.lon_deg, 5))
    expected_grid = mgrs.MGRS().toMGRS(primary.lat_deg, primary.lon_deg, MGRSPrecision=5)
    assert match[5].replace(" ", "") == expected_grid
    event = next(e for e in log.events if e.name == "result")
    # the CUM/DRL primary's radius is the posterior's, stated as the log's result has it
    assert event.detail["radius_source"] == "posterior"
    assert float(match[6].replace(",", "")) == pytest.approx(event.detail["radius_95_m"],
                                                             abs=0.051)
    assert event.detail["text"].splitlines() == lines[-3:]
    assert event.detail["measurements"] == len(log.measurements)
    threshold = next((e for e in log.events if e.name == "threshold_reached"), None)
    if event.detail["state"] == "held":
        assert threshold is not None
        assert event.detail["held_since_m"] >= threshold.detail["flight_distance_m"]
        assert match[7].startswith("held below 20 m since ")
    assert lines[-4].split()[0] == "HYBRID"  # the table stays, above the result
