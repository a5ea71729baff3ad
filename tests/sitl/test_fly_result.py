"""`companion fly --sitl-stub` as a real process: its last line block is the result, the same
point as the field log's final primary estimate, in degrees and MGRS, and the same block as
the log's `result` event; and the log's `vehicle` records follow the vehicle along the survey."""

from __future__ import annotations

import itertools
import math
import re
import subprocess
import sys
from pathlib import Path
from statistics import median

import mgrs
import pytest

from companion.fieldlog import FieldLog, read_field_log
from companion.flight.status import status_period_s
from companion.flight.track import ALTITUDE_TOLERANCE_M

pytestmark = pytest.mark.sitl

REPO = Path(__file__).resolve().parents[2]
HEAD = re.compile(r"^Emitter: (\d+\.\d{5}) ([NS]) (\d+\.\d{5}) ([EW]) \(([0-9A-Z ]+)\), "
                  r"95 %: ([\d.,]+) m, (.+)$")


SPEEDUP = 50


@pytest.fixture(scope="module")
def flight(tmp_path_factory: pytest.TempPathFactory) -> tuple[list[str], Path]:
    """One paper.yaml flight at 50x: its console lines and its field log's path."""
    log_path = tmp_path_factory.mktemp("result") / "flight.jsonl"
    done = subprocess.run(
        [sys.executable, "-m", "companion.cli", "fly", "missions/paper.yaml", "--sitl-stub",
         "--speedup", str(SPEEDUP), "--log", str(log_path)],
        cwd=REPO, capture_output=True, text=True, timeout=300, check=False)
    assert done.returncode == 0, done.stderr
    return done.stdout.strip().splitlines(), log_path


def test_fly_ends_with_the_result(flight: tuple[list[str], Path]) -> None:
    lines, log_path = flight
    # the steps before the first waypoint, in order, each once
    assert re.match(r"connecting to udpin://127\.0\.0\.1:\d+ \(up to 30 s\)$", lines[0])
    assert re.match(r"autopilot found: px4 on udpin://127\.0\.0\.1:\d+$", lines[1])
    assert lines[2:4] == ["mission uploaded and verified: 121 waypoints",
                          "armed; taking off and flying the survey"]
    assert lines[4].startswith("wp    1/121")
    start = max(i for i, line in enumerate(lines) if line.startswith("Emitter: "))
    block = lines[start:]
    match = HEAD.match(block[0])
    assert match, block
    lat = float(match[1]) * (1 if match[2] == "N" else -1)
    lon = float(match[3]) * (1 if match[4] == "E" else -1)
    log = read_field_log(log_path)
    # the first reading at the flight altitude, not low in the climb (20 m above home, within
    # the tolerance a waypoint's position is chosen by)
    assert abs(log.measurements[0].up_m - 20.0) <= ALTITUDE_TOLERANCE_M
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
    assert event.detail["text"].splitlines() == block
    # a simulated radio judges on the truth; the block also says what the radius alone would
    assert event.detail["error_source"] == "truth"
    assert block[-1].startswith("  without the truth (the 95 % radius, as a real flight judges): ")
    assert len(block) == 4
    assert event.detail["measurements"] == len(log.measurements)
    threshold = next((e for e in log.events if e.name == "threshold_reached"), None)
    if event.detail["state"] == "held":
        assert threshold is not None
        assert event.detail["held_since_m"] >= threshold.detail["flight_distance_m"]
        assert match[7].startswith("held below 20 m since ")
    assert lines[start - 1].split()[0] == "HYBRID"  # the table stays, above the result


def _on_the_legs(log: FieldLog) -> list[int]:
    """Indices of the vehicle records between the first and the last measurement."""
    t0, t1 = log.measurements[0].t_mono_s, log.measurements[-1].t_mono_s
    return [i for i, v in enumerate(log.vehicle) if t0 <= v.t_mono_s <= t1]


def test_vehicle_records_follow_the_vehicle(flight: tuple[list[str], Path]) -> None:
    log = read_field_log(flight[1])
    vehicle = log.vehicle
    legs = _on_the_legs(log)
    assert len(legs) >= 10
    # one record per period of the companion's clock (a scheduling delay makes some later)
    gaps = [b.t_mono_s - a.t_mono_s for a, b in itertools.pairwise(vehicle)]
    period = status_period_s(SPEEDUP)  # a loaded machine's event loop wakes late, never early
    assert 0.95 * period <= median(gaps) <= 1.6 * period
    assert all(v.link == "ok" and v.flight_mode == "MISSION" for i, v in enumerate(vehicle)
               if i in legs)
    # the stub's battery drains along the flight and is reported
    battery = [v.battery_pct for v in vehicle if v.battery_pct is not None]
    assert battery[0] > battery[-1]
    # on the legs at the survey's height; along the middle of a leg (east-west; the records
    # are 50 m apart at 50x, the turns and the speeding up after them are nearer the ends) the
    # heading is the direction of travel and the speed the mission's
    speed = log.header["mission"]["flight"]["speed_m_s"]
    west = min(m.east_m for m in log.measurements) + 5 * speed
    east = max(m.east_m for m in log.measurements) - 5 * speed
    speeds = []
    for i in legs[1:]:
        a, b = vehicle[i - 1], vehicle[i]
        assert abs(b.up_m - 20.0) < 1.0
        if abs(b.north_m - a.north_m) > 0.5 or not all(west <= v.east_m <= east
                                                       for v in (a, b)):
            continue
        course = math.degrees(math.atan2(b.east_m - a.east_m, b.north_m - a.north_m)) % 360
        assert b.heading_deg is not None
        assert abs((b.heading_deg - course + 180) % 360 - 180) < 5
        assert b.ground_speed_m_s is not None
        speeds.append(b.ground_speed_m_s)
    assert len(speeds) >= 0.25 * (len(legs) - 1)
    # the speed is from the positions' arrival times: a loaded companion's jitter shows in one
    # record (7.3 m/s seen under stress-ng), not in their median
    assert median(speeds) == pytest.approx(speed, rel=0.1)
    assert all(0.5 * speed < v < 1.5 * speed for v in speeds)
