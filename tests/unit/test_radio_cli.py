"""``companion radios`` and ``companion radio measure``, and the soapy driver where SoapySDR
imports (Debian's python3-soapysdr; .ci/run installs it where it can)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import yaml
from sigmf.sigmffile import SigMFFile

from companion.channel import PathLossModel
from companion.cli import main
from companion.commands.radios import driver_status
from companion.errors import ConfigError, ReceiverError
from companion.radio import driver_names, make_driver
from companion.radio.driver import RadioContext
from companion.radio.recorder import EXTENSION
from companion.radio.soapy import status as soapy_status

CONTEXT = RadioContext(channel=PathLossModel(tx_power_dbm=0, pl0_db=40), target_enu_m=(0, 0, 0),
                       seed=0)
FS_HZ = 1e6


def test_radios_lists_every_driver_with_a_reason(capsys: pytest.CaptureFixture[str]) -> None:
    statuses = {s.name: s for s in driver_status()}
    assert {"simulated", "rtlsdr", "sigmf", "soapy"} <= set(statuses)
    assert set(driver_names()) <= set(statuses)
    assert statuses["sigmf"].usable
    assert all(s.reason for s in statuses.values())
    assert main(["radios"]) == 0
    printed = capsys.readouterr().out
    assert all(name in printed for name in statuses)


def write_tone(path: Path, power_dbfs: float) -> None:
    t = np.arange(32 * 1024) / FS_HZ
    (10 ** (power_dbfs / 20) * np.exp(2j * np.pi * 25e3 * t)).astype(np.complex64).tofile(
        path.with_suffix(".sigmf-data"))
    meta = SigMFFile(data_file=str(path.with_suffix(".sigmf-data")),
                     global_info={"core:datatype": "cf32_le", "core:sample_rate": FS_HZ})
    meta.add_capture(0, metadata={"core:frequency": 868e6})
    meta.tofile(str(path.with_suffix(".sigmf-meta")))


def test_measure_prints_one_reading_as_json(tmp_path: Path,
                                            capsys: pytest.CaptureFixture[str]) -> None:
    write_tone(tmp_path / "bench", -23.0)
    assert main(["radio", "measure", "sigmf", "-o", f"path={tmp_path / 'bench'}",
                 "-o", "bandwidth_hz=100e3", "-o", "calibration_db=-55"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["power_dbfs"] == pytest.approx(-23.0, abs=0.2)
    assert result["rssi_dbm"] == pytest.approx(-78.0, abs=0.2)
    assert result["iq_samples"] == 32 * 1024
    assert result["clipped"] is False
    assert result["center_hz"] == 868e6


def test_measure_the_simulated_driver(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["radio", "measure", "simulated"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["rssi_dbm"] < 0
    assert result["clipped"] is False


def test_measure_reports_a_bad_option_in_one_line(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["radio", "measure", "sigmf", "-o", "nonsense"]) == 2
    assert capsys.readouterr().err.startswith("ConfigError: --option")


SOAPY_USABLE, SOAPY_REASON = soapy_status()


@pytest.mark.skipif(not SOAPY_USABLE, reason=f"SoapySDR does not import: {SOAPY_REASON}")
async def test_soapy_driver_opens_a_device_and_reports_read_errors() -> None:
    radio = make_driver("soapy", {"device": "driver=null", "center_hz": 100e6,
                                  "bandwidth_hz": 1e5, "gain_db": 10}, CONTEXT)
    try:
        with pytest.raises(ReceiverError, match="readStream"):  # the null device streams nothing
            await radio.read((0.0, 0.0, 0.0), 1, 0.0)
    finally:
        await radio.close()
    with pytest.raises(ReceiverError, match="no-such-sdr"):
        make_driver("soapy", {"device": "driver=no-such-sdr", "center_hz": 100e6,
                              "bandwidth_hz": 1e5}, CONTEXT)


@pytest.mark.skipif(SOAPY_USABLE, reason="SoapySDR imports here")
def test_soapy_driver_without_bindings_is_unusable_and_names_the_package() -> None:
    assert "python3-soapysdr" in SOAPY_REASON
    with pytest.raises(ConfigError, match="python3-soapysdr"):
        make_driver("soapy", {"center_hz": 100e6, "bandwidth_hz": 1e5}, CONTEXT)


def test_soapy_without_bindings_reports_the_reason_in_radios() -> None:
    import subprocess
    import sys

    code = ("import sys; sys.modules['SoapySDR'] = None\n"  # what a missing module raises
            "from companion.commands.radios import driver_status\n"
            "print([(s.usable, s.reason) for s in driver_status() if s.name == 'soapy'][0])")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout
    assert out.startswith("(False,")
    assert "python3-soapysdr" in out


def write_bench_capture(path: Path, power_dbfs: float, gain_db: float) -> None:
    """A recorded tone of ``power_dbfs`` taken at receiver gain ``gain_db``."""
    t = np.arange(16 * 1024) / FS_HZ
    (10 ** (power_dbfs / 20) * np.exp(2j * np.pi * 25e3 * t)).astype(np.complex64).tofile(
        path.with_suffix(".sigmf-data"))
    meta = SigMFFile(data_file=str(path.with_suffix(".sigmf-data")),
                     global_info={"core:datatype": "cf32_le", "core:sample_rate": FS_HZ,
                                  "core:extensions": [EXTENSION]})
    meta.add_capture(0, metadata={"core:frequency": 868e6, "companion:gain_db": gain_db})
    meta.tofile(str(path.with_suffix(".sigmf-meta")))


def test_a_bench_session_builds_the_per_gain_calibration(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """radio measure --distance-m --append, reading by reading at two gains, then calibrate
    with the transmitter's power and free space at d0 gives each gain's dBFS->dBm offset."""
    channel = PathLossModel(tx_power_dbm=10.0, pl0_db=31.2, exponent=2.0)  # 868 MHz, d0 1 m
    offsets = {20.0: 0.0, 40.0: -20.0}  # dBm - dBFS: 20 dB more gain reads 20 dB more dBFS
    bench = tmp_path / "bench.csv"
    for distance in (2.0, 4.0, 8.0, 16.0):
        for gain, offset in offsets.items():
            capture = tmp_path / f"d{distance:g}g{gain:g}"
            dbm = float(channel.mean_rssi_dbm(distance))
            write_bench_capture(capture, dbm - offset, gain)
            assert main(["radio", "measure", "sigmf", "-o", f"path={capture}",
                         "-o", "bandwidth_hz=100e3", "--distance-m", str(distance),
                         "--append", str(bench)]) == 0
    printed = capsys.readouterr().out
    assert "appended to" in printed
    assert "(8 readings)" in printed
    out = tmp_path / "radio.yaml"
    assert main(["calibrate", str(bench), "--tx-power", "10", "--free-space-at", "868e6",
                 "--out", str(out)]) == 0
    section = yaml.safe_load(out.read_text())["radio"]
    got = section["options"]["calibration_db"]
    assert set(got) == set(offsets)
    for gain, offset in offsets.items():
        assert got[gain] == pytest.approx(offset, abs=0.3)
    assert section["path_loss"]["exponent"] == pytest.approx(2.0, abs=0.05)


def test_a_bench_row_needs_distance_and_file(tmp_path: Path,
                                            capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["radio", "measure", "simulated", "--append", str(tmp_path / "b.csv")]) == 2
    assert capsys.readouterr().err.strip() == (
        "ConfigError: --distance-m: a bench row needs both --distance-m D and --append "
        "BENCH.csv")
    other = tmp_path / "other.csv"
    other.write_text("distance_m,rssi_dbm\n1,-40\n")
    assert main(["radio", "measure", "simulated", "--distance-m", "3",
                 "--append", str(other)]) == 2
    assert "has other columns" in capsys.readouterr().err


def test_a_clipped_bench_reading_is_not_appended(tmp_path: Path,
                                                 capsys: pytest.CaptureFixture[str]) -> None:
    write_bench_capture(tmp_path / "hot", 6.0, 40.0)  # above full scale: clipped
    bench = tmp_path / "bench.csv"
    assert main(["radio", "measure", "sigmf", "-o", f"path={tmp_path / 'hot'}",
                 "-o", "bandwidth_hz=100e3", "--distance-m", "1", "--append", str(bench)]) == 1
    assert "not appended" in capsys.readouterr().out
    assert not bench.exists()
