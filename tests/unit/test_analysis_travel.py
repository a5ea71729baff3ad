"""An imported log's travel and its ground rows (issue 23): the flown distance is horizontal
and GPS jitter adds nothing to it; rows logged on the ground before take-off and after landing
are dropped, counted and said. The logs come from companion.analysis.synthetic (independent
of companion.world), at 30 Hz."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from companion.analysis.ground_rows import ground_rows
from companion.analysis.importers import import_log
from companion.analysis.synthetic import write_flight_csv
from companion.localization.binning import TRAVEL_STEP_M, Odometer, travel_m

REPO = Path(__file__).resolve().parents[2]
SURVEY = {"width_m": 300.0, "height_m": 300.0, "spacing_m": 30.0}  # 3,600 m of legs


@pytest.mark.parametrize("gps_noise_m", [0.0, 0.1, 0.3])
def test_a_30hz_flight_with_gps_jitter_reads_its_horizontal_length(
        tmp_path: Path, gps_noise_m: float) -> None:
    """0.3 m of altitude jitter per sample (3-D steps made this flight 6,900 m and more) and
    horizontal jitter up to 0.3 m: the flown distance is the path's length within 3 %."""
    flight = write_flight_csv(tmp_path / "flight.csv", seed=31, **SURVEY, alt_noise_m=0.3,
                              gps_noise_m=gps_noise_m)
    assert flight.horizontal_m == pytest.approx(3600.0)
    log = import_log(flight.path, None, None)
    flown_m = max(m.flight_distance_m for m in log.measurements)
    assert flown_m == pytest.approx(flight.horizontal_m, rel=0.03 if gps_noise_m else 0.005)


def test_analyze_says_the_flown_distance_and_the_ground_rows(tmp_path: Path) -> None:
    flight = write_flight_csv(tmp_path / "flight.csv", seed=32, **SURVEY, alt_noise_m=0.3,
                              gps_noise_m=0.1, land_s=5.0, dropout_pct=0.0,
                              low_quality_pct=0.0)
    proc = subprocess.run(
        [sys.executable, "-m", "companion.cli", "analyze", str(flight.path), "--out",
         str(tmp_path / "out")], cwd=REPO, capture_output=True, text=True, timeout=300,
        check=False)
    assert (proc.returncode, proc.stderr) == (0, "")
    said = proc.stdout.split(" on the ground before take-off or after landing dropped")[0]
    dropped = int(said.rsplit(" ", 1)[1])
    # 3 s standing before the climb and 5 s after the descent, at 30 Hz, and the first and
    # last 2 m of the climb and the descent (1 s each at 2 m/s), give or take the jitter
    assert flight.standing >= (3 + 5) * 30
    assert flight.standing + 2 * 20 <= dropped <= flight.standing + 2 * 40
    flown_m = float(proc.stdout.split(" m flown")[0].rsplit(" ", 1)[1].replace(",", ""))
    assert flown_m == pytest.approx(3600.0, rel=0.02)


def test_ground_rows_only_at_the_ends_of_a_log_that_starts_or_ends_on_the_ground() -> None:
    rng = np.random.default_rng(5)
    cruise = 120.0 + rng.normal(0, 0.3, 500)
    ground = 100.0 + rng.normal(0, 0.3, 50)
    climb = np.linspace(100.0, 120.0, 40)
    flight = np.concatenate([ground, climb, cruise, climb[::-1], ground])
    marked = ground_rows(flight)
    # the standing rows and the climb's first 2 m (+- the jitter) at each end; nothing else
    assert marked[:50].all()
    assert marked[-50:].all()
    assert 50 + 3 <= marked[:90].sum() <= 50 + 7
    assert not marked[90:-90].any()
    # starts and ends in the air: nothing
    assert not ground_rows(cruise).any()
    # a flat log (a mast, a ground vehicle): nothing
    assert not ground_rows(ground).any()
    # a dip to the ground mid-flight is flight
    assert not ground_rows(np.concatenate([cruise, ground, cruise])).any()
    # a log that never leaves the ground after a first high row: all rows from the end
    assert ground_rows(np.concatenate([cruise, ground]))[-50:].all()


def test_the_odometer_ignores_jitter_about_a_hover_and_counts_a_leg() -> None:
    rng = np.random.default_rng(6)
    hover = rng.normal(0.0, 0.3, (3000, 3))  # 100 s at 30 Hz, 0.3 m of jitter
    assert travel_m(hover)[-1] < 2 * TRAVEL_STEP_M
    leg = np.column_stack([np.linspace(0.0, 100.0, 417), np.zeros(417), 20 + hover[:417, 2]])
    travel = travel_m(leg)
    assert 100.0 - TRAVEL_STEP_M < travel[-1] <= 100.0 + 1e-9
    assert np.all(np.diff(travel) >= 0)
    # streamed one position at a time, the same
    odometer = Odometer()
    assert [odometer.add(e, n) for e, n, _ in leg] == travel.tolist()
    # every step counted (a simulation's exact positions): the horizontal path, 3-D never
    assert travel_m(leg, 0.0)[-1] == pytest.approx(100.0)
