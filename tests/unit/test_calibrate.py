"""Calibration recovers a known channel from synthetic readings (and agrees with polyfit)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import yaml

from companion.calibrate import fit_path_loss, read_csv
from companion.channel import PathLossModel
from companion.cli import main
from companion.config import parse_mission
from companion.errors import ConfigError

MISSION = Path(__file__).parents[2] / "missions" / "paper.yaml"
MODEL = PathLossModel(tx_power_dbm=20.0, pl0_db=40.0, exponent=2.7, shadowing_sigma_db=3.0)


def synthetic(n: int = 400, seed: int = 3) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    distance = rng.uniform(5.0, 300.0, n)
    return distance, MODEL.sample_rssi_dbm(distance, rng)


def test_recovers_pl0_exponent_and_sigma() -> None:
    distance, rssi = synthetic()
    fit = fit_path_loss(distance, rssi, tx_power_dbm=20.0)
    assert fit.pl0_db == pytest.approx(40.0, abs=1.0)
    assert fit.exponent == pytest.approx(2.7, abs=0.05)
    assert fit.sigma_db == pytest.approx(3.0, abs=0.3)
    assert fit.pl0_ci is not None
    assert fit.pl0_ci[0] < 40.0 < fit.pl0_ci[1]
    assert fit.exponent_ci[0] < 2.7 < fit.exponent_ci[1]
    assert fit.sigma_ci[0] < 3.0 < fit.sigma_ci[1]
    slope, intercept = np.polyfit(np.log10(distance), rssi, 1)  # the oracle
    assert fit.exponent == pytest.approx(-slope / 10)
    assert fit.pl0_db == pytest.approx(20.0 - intercept)


def test_intervals_cover_the_truth_at_their_level() -> None:
    hits = 0
    for seed in range(200):
        fit = fit_path_loss(*synthetic(n=30, seed=seed), tx_power_dbm=20.0, confidence=0.9)
        hits += fit.exponent_ci[0] < 2.7 < fit.exponent_ci[1]
    assert 0.84 < hits / 200 < 0.96


def test_dbfs_readings_with_a_reference_give_the_offset() -> None:
    distance, rssi = synthetic()
    fit = fit_path_loss(distance, rssi + 70.0, tx_power_dbm=20.0, reference_pl0_db=40.0)
    assert fit.calibration_db is not None
    assert fit.calibration_db[None] == pytest.approx(-70.0, abs=1.0)
    assert fit.pl0_db == 40.0
    assert fit.radio_section()["radio"]["options"]["calibration_db"] == pytest.approx(-70, abs=1)


def test_too_few_readings_are_refused() -> None:
    with pytest.raises(ConfigError, match="need >= 3"):
        fit_path_loss([10.0, 10.0, 10.0], [-50.0, -51.0, -52.0], tx_power_dbm=20.0)


def test_cli_fits_a_csv_and_writes_a_pasteable_radio_section(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    distance, rssi = synthetic()
    data = tmp_path / "bench.csv"
    data.write_text("distance_m,rssi_dbm\n" + "".join(
        f"{d:.3f},{r:.3f}\n" for d, r in zip(distance, rssi, strict=True)))
    out = tmp_path / "radio.yaml"
    assert main(["calibrate", str(data), "--tx-power", "20", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "exponent" in printed
    assert "95%" in printed
    section = yaml.safe_load(out.read_text())
    mission = parse_mission({**yaml.safe_load(MISSION.read_text()), **section})
    assert mission.radio.path_loss.exponent == pytest.approx(2.7, abs=0.05)


def test_cli_fits_a_field_log_with_a_known_target(tmp_path: Path) -> None:
    distance, rssi = synthetic(n=300)
    lines = [{"kind": "header", "schema_version": 1}]
    for i, (d, r) in enumerate(zip(distance, rssi, strict=True)):
        lines.append({"kind": "measurement", "waypoint_index": i, "t_mono_s": float(i),
                      "t_utc": "", "lat_deg": 0.0, "lon_deg": 0.0, "alt_rel_m": 0.0,
                      "east_m": 0.0, "north_m": 0.0, "up_m": 0.0, "rssi_dbm": float(r),
                      "range_m": 0.0, "samples": 1, "flight_distance_m": 0.0,
                      "true_range_m": float(d)})
    log = tmp_path / "flight.jsonl"
    log.write_text("".join(json.dumps(line) + "\n" for line in lines))
    out = tmp_path / "radio.yaml"
    assert main(["calibrate", str(log), "--tx-power", "20", "--out", str(out)]) == 0
    assert yaml.safe_load(out.read_text())["radio"]["path_loss"]["exponent"] == pytest.approx(
        2.7, abs=0.2)


def test_each_gain_gets_its_own_offset() -> None:
    """Readings at two gains share the exponent; each gain's dBFS->dBm offset is fitted."""
    distance, rssi = synthetic()
    gain = np.where(np.arange(len(distance)) % 2 == 0, 10.0, 30.0)
    offset = np.where(gain == 10.0, -60.0, -80.0)  # more gain: more dBFS for the same dBm
    fit = fit_path_loss(distance, rssi - offset, tx_power_dbm=20.0, reference_pl0_db=40.0,
                        gain_db=gain)
    assert fit.calibration_db is not None
    assert fit.calibration_ci is not None
    for g, true in ((10.0, -60.0), (30.0, -80.0)):  # each inside its 95 % interval
        assert fit.calibration_ci[g][0] < true < fit.calibration_ci[g][1]
    # the offsets' difference is what the gains changed, known far better than either offset
    # (extrapolated to d0 = 1 m)
    assert fit.calibration_db[30.0] - fit.calibration_db[10.0] == pytest.approx(-20.0, abs=0.8)
    assert fit.exponent == pytest.approx(2.7, abs=0.1)
    options = fit.radio_section()["radio"]["options"]["calibration_db"]
    assert set(options) == {10.0, 30.0}


def test_missing_tx_power_is_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]
                                      ) -> None:
    data = tmp_path / "bench.csv"
    data.write_text("distance_m,rssi_dbm\n1,-40\n2,-46\n4,-52\n")
    with pytest.raises(SystemExit) as stop:
        main(["calibrate", str(data)])
    assert stop.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].endswith("the following arguments are required: --tx-power")


def test_a_spreadsheet_csv_reads_as_the_comma_one(tmp_path: Path) -> None:
    """A bench file saved by a spreadsheet in a decimal-comma locale (``;`` between cells,
    capitalised names, an empty gain cell) reads as the plain CSV does."""
    distance, rssi = synthetic(n=40)
    plain, sheet = tmp_path / "plain.csv", tmp_path / "sheet.csv"
    plain.write_text("distance_m,rssi_dbm,gain_db\n" + "".join(
        f"{d:.3f},{r:.3f},{'' if i == 3 else '30'}\n"
        for i, (d, r) in enumerate(zip(distance, rssi, strict=True))))
    sheet.write_text("Distance_m;RSSI_dBm;Gain_dB\n" + "".join(
        f"{d:.3f};{r:.3f};{'' if i == 3 else '30'}\n".replace(".", ",")
        for i, (d, r) in enumerate(zip(distance, rssi, strict=True))))
    a, b = read_csv(plain), read_csv(sheet)
    np.testing.assert_array_equal(a.distance_m, b.distance_m)
    np.testing.assert_array_equal(a.rssi, b.rssi)
    assert a.gain_db is not None
    assert b.gain_db is not None
    np.testing.assert_array_equal(a.gain_db, b.gain_db)
    assert np.isnan(b.gain_db[3])


def test_a_bench_file_without_the_columns_is_one_line(tmp_path: Path) -> None:
    data = tmp_path / "bench.csv"
    data.write_text("range,level\n10,-40\n")
    with pytest.raises(ConfigError, match="needs columns distance_m and rssi_dbm"):
        read_csv(data)
    data.write_text("distance_m,rssi_dbm\n10,strong\n")
    with pytest.raises(ConfigError, match="not a number"):
        read_csv(data)
