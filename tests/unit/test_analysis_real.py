"""`companion analyze` on a real-like log: a 30 Hz readings CSV (uncalibrated dB, a quality
column, 7 dB shadowing correlated along the path) without a mission, through the real CLI in
a subprocess; the channel fit against scipy's least squares; the CSV's one-line errors.

Bounds: over seeds 1-8 of this 300 x 280 m flight (about 11,900 rows), the fitted position was
2.8-53 m from the truth and n 3.64-4.72 (true 4); with 7 dB of shadowing correlated over 30 m
there are only some 90 independent stretches of path. The tests allow 60 m and |n - 4| <= 0.8.
Without the quality gate the junk readings pull n to about 3.2 and sigma above 11 dB.
"""

from __future__ import annotations

import csv
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.optimize import least_squares

from companion.analysis.channel_fit import autocorrelation_along_path, exponential_decorrelation
from companion.analysis.ground_rows import AIRBORNE_ABOVE_M
from companion.analysis.importers import import_log
from companion.analysis.replay import replay_log
from companion.analysis.synthetic import (
    LOW_QUALITY,
    SyntheticFlight,
    shadowing_db,
    write_flight_csv,
)
from companion.cli import main
from companion.config import load_mission
from companion.geo import GeoOrigin
from companion.localization.binning import bin_by_travel
from companion.localization.ml_channel.kernel import HUBER_K

REPO = Path(__file__).resolve().parents[2]
MAX_ERROR_M = 60.0
EXPONENT_TOLERANCE = 0.8


@pytest.fixture(scope="module")
def flight(tmp_path_factory: pytest.TempPathFactory) -> SyntheticFlight:
    return write_flight_csv(tmp_path_factory.mktemp("real") / "flight.csv", seed=2,
                            width_m=300.0, height_m=280.0)


def test_a_30hz_csv_without_mission_through_the_cli(flight: SyntheticFlight,
                                                     tmp_path: Path) -> None:
    out = tmp_path / "out"
    proc = subprocess.run(
        [sys.executable, "-m", "companion.cli", "analyze", str(flight.path), "--min-quality",
         str(LOW_QUALITY), "--out", str(out)],
        cwd=REPO, capture_output=True, text=True, timeout=300, check=False)
    assert (proc.returncode, proc.stderr) == (0, "")
    ground, lost, low = _counts(flight)
    assert (f"{flight.rows} rows ({lost} lost, {ground} on the ground before take-off or after "
            f"landing dropped, {low} below quality {LOW_QUALITY:g} dropped)") in proc.stdout
    assert "every strategy's ranges use this fit" in proc.stdout
    with (out / "flight" / "estimates.csv").open() as f:
        rows = [r for r in csv.DictReader(f) if (r["strategy"], r["reference"]) == ("ML", "DRL")]
    final = np.array([float(rows[-1]["east_m"]), float(rows[-1]["north_m"])])
    assert np.linalg.norm(final - flight.target_enu_m[:2]) < MAX_ERROR_M
    n = float(proc.stdout.split("exponent n ")[1].split(",")[0])
    assert abs(n - flight.exponent) <= EXPONENT_TOLERANCE
    report = (out / "report.html").read_text()
    assert "decorrelation distance" in report
    assert report.count("data:image/png;base64,") == 5  # the four figures and the residuals
    assert (out / "flight" / "channel_residuals.png").is_file()
    with (out / "flight" / "anchors.csv").open() as f:
        anchors = list(csv.DictReader(f))
    assert sum(int(a["readings"]) for a in anchors) == flight.rows - ground - lost - low


def _counts(flight: SyntheticFlight) -> tuple[int, int, int]:
    """The rows left out, each once: on the ground (this flight climbs straight up from its
    first row: the rows at most AIRBORNE_ABOVE_M above it, before the first above), lost
    (no RSSI) and below quality among the rest."""
    with flight.path.open() as f:
        rows = list(csv.DictReader(f))
    first = float(rows[0]["alt"])
    ground = next(i for i, r in enumerate(rows) if float(r["alt"]) > first + AIRBORNE_ABOVE_M)
    low = [float(r["quality"]) < LOW_QUALITY for r in rows[ground:]]
    lost = sum(1 for r, bad in zip(rows[ground:], low, strict=True)
               if not r["rssi_db"] and not bad)
    return ground, lost, sum(low)


def test_the_quality_gate_is_what_makes_the_fit(flight: SyntheticFlight) -> None:
    gated = replay_log(import_log(flight.path, None, None, min_quality=LOW_QUALITY))
    raw = replay_log(import_log(flight.path, None, None))
    assert gated.imported["below_quality"] == _counts(flight)[2]
    assert raw.imported["below_quality"] == 0
    assert gated.channel_fit is not None
    assert raw.channel_fit is not None
    assert gated.channel_fit.sigma_db == pytest.approx(flight.sigma_db, abs=1.0)
    assert raw.channel_fit.sigma_db > flight.sigma_db + 3.0


def test_the_bins_are_the_readings_binned_by_travel(flight: SyntheticFlight) -> None:
    log = import_log(flight.path, None, None, min_quality=LOW_QUALITY)
    replay = replay_log(log, bin_m=20.0)
    ms = log.measurements
    position = np.array([[m.east_m, m.north_m, m.up_m] for m in ms])
    rssi = np.array([m.rssi_dbm for m in ms])
    bins = bin_by_travel(position, np.ones(len(ms)), 20.0)
    np.testing.assert_allclose(replay.anchors_enu_m, bins.positions_enu_m)
    means = [rssi[bins.member == b].mean() for b in bins.index]
    np.testing.assert_allclose(replay.rssi_dbm, means, atol=1e-9)
    fit = replay.channel_fit
    assert fit is not None
    expected = 10 ** ((fit.a_db - np.asarray(means)) / (10 * fit.exponent))
    np.testing.assert_allclose(replay.range_m, expected, rtol=1e-9)
    assert replay.bin_m == 20.0
    assert replay.channel_fitted


def test_channel_fit_agrees_with_scipy_least_squares_on_four_parameters(
        flight: SyntheticFlight) -> None:
    replay = replay_log(import_log(flight.path, None, None, min_quality=LOW_QUALITY))
    fit = replay.channel_fit
    assert fit is not None
    a, y = replay.anchors_enu_m, replay.rssi_dbm

    def residual(p: np.ndarray) -> np.ndarray:  # the oracle: all four parameters at once
        d = np.linalg.norm(a - [p[0], p[1], 0.0], axis=1)
        return y - (p[2] - 10 * p[3] * np.log10(d))

    # ML-CH's Huber loss at its own scale: scipy's robust least squares with the same
    oracle = least_squares(residual, [150.0, 140.0, 50.0, 3.0], loss="huber",
                           f_scale=HUBER_K * fit.anchor_sigma_db).x
    assert not fit.outside
    np.testing.assert_allclose(fit.position_enu_m[:2], oracle[:2], atol=0.5)
    assert (fit.a_db, fit.exponent) == pytest.approx((oracle[2], oracle[3]), abs=0.05)
    assert 0 < fit.predicted_error_m < 100


def test_decorrelation_distance_of_gudmundson_shadowing() -> None:
    rng = np.random.default_rng(5)
    step = np.full(200_000, 0.25)
    x = shadowing_db(step, 7.0, 30.0, rng)
    lags, rho = autocorrelation_along_path(np.cumsum(step), x)
    dc, share = exponential_decorrelation(lags, rho)
    assert dc == pytest.approx(30.0, rel=0.15)
    assert share == pytest.approx(1.0, abs=0.1)


def test_with_a_mission_its_channel_and_frame_are_used(flight: SyntheticFlight,
                                                       tmp_path: Path) -> None:
    text = flight.path.read_text().replace("rssi_db", "rssi_dbm", 1)
    calibrated = tmp_path / "calibrated.csv"
    calibrated.write_text(text)
    mission = tmp_path / "m.yaml"
    mission.write_text("origin: {lat_deg: 35.7275, lon_deg: -78.696, alt_m: 100}\n"
                       "radio: {tx_power_dbm: 60, path_loss: {pl0_db: 0, exponent: 4}}\n")
    code = main(["analyze", str(calibrated), "--mission", str(mission), "--min-quality", "0.5",
                 "--out", str(tmp_path / "out"), "-q"])
    assert code == 0
    m = load_mission(mission)
    replay = replay_log(import_log(calibrated, m, GeoOrigin(lat_deg=35.7275, lon_deg=-78.696,
                                                            alt_m=100.0), min_quality=0.5))
    assert not replay.channel_fitted
    assert replay.mission.radio.path_loss.exponent == 4.0
    np.testing.assert_allclose(replay.range_m, 10 ** ((60.0 - replay.rssi_dbm) / 40.0))


def _write(path: Path, header: str, *rows: str) -> Path:
    path.write_text("\n".join([header, *rows]) + "\n")
    return path


@pytest.mark.parametrize(("header", "rows", "args", "expected"), [
    ("time,lat,lon,alt,quality", ["0,35.7,-78.6,100,1"], [],
     "FieldLogError: {p}: no column 'rssi_dbm' or 'rssi_db' (columns: time, lat, lon, alt, "
     "quality); name the RSSI column rssi_dbm (calibrated dBm) or rssi_db (uncalibrated dB)"),
    ("time,lon,alt,rssi_db", ["0,-78.6,100,-50"], [],
     "FieldLogError: {p}: no column 'lat' (columns: time, lon, alt, rssi_db); name the "
     "columns time, lat, lon, alt, rssi_dbm or rssi_db[, quality]"),
    ("time,lat,lon,alt,rssi_db", ["0,35.7,-78.6,100,-50", "1,35.7,-78.6,100,strong"], [],
     "FieldLogError: {p}: line 3: rssi_db 'strong' is not a number (leave the cell empty "
     "for a lost reading)"),
    ("time,lat,lon,alt,rssi_db", ["0,357000000,-78.6,100,-50"], [],
     "FieldLogError: {p}: line 2: lat 3.57e+08 is outside -90..90 (WGS84 degrees expected; "
     "divide 1e-7 degree integers by 1e7)"),
    ("time,lat,lon,alt,rssi_db", ["0,35.7,-78.6,100,-50"], ["--min-quality", "0.5"],
     "FieldLogError: {p}: no quality column for the quality gate 0.5 (columns: time, lat, "
     "lon, alt, rssi_db); add one or leave out --min-quality and radio.min_quality"),
])
def test_bad_csv_is_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str], header: str,
                             rows: list[str], args: list[str], expected: str) -> None:
    path = _write(tmp_path / "bad.csv", header, *rows)
    code = main(["analyze", str(path), "--out", str(tmp_path / "out"), *args])
    assert code != 0
    assert capsys.readouterr().err.strip() == expected.format(p=path)
