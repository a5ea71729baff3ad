"""The real `companion` console script in a subprocess: outputs, one-line errors, exit codes."""

from __future__ import annotations

import csv
import importlib.util
import re
import subprocess
import sys
from pathlib import Path

import pytest

from companion.flight.connection_url import check_connection_url
from companion.flight.stub_process import free_udp_port
from companion.localization import STRATEGIES
from companion.localization.strategies import PAPER_STRATEGIES

REPO = Path(__file__).resolve().parents[2]


def companion(*args: str, cwd: Path = REPO) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "companion.cli", *args], cwd=cwd,
                          capture_output=True, text=True, timeout=300)


def test_simulate_writes_summary_curves_and_figures(tmp_path: Path) -> None:
    out = tmp_path / "out"
    r = companion("simulate", "missions/paper.yaml", "--trials", "8", "--grid", "3",
                  "--out", str(out), "--workers", "1")
    assert r.returncode == 0, r.stderr
    assert "CUM" in r.stdout
    assert "flight dist" in r.stdout
    assert re.search(r"simulate: 9 strategies x 2 references in \d+\.\d s wall time on 1 "
                     r"worker", r.stdout)
    with (out / "summary.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert {r["targets"] for r in rows} == {"fixed", "grid"}
    # by default the paper's eight and ML (paper.yaml's own strategy is CUM)
    assert [r["strategy"] for r in rows[::2]][:9] == [*PAPER_STRATEGIES, "ML"]
    assert len(rows) == 2 * (len(PAPER_STRATEGIES) + 1) * 2
    assert set(rows[0]) >= {"strategy", "reference", "long_term_rmse_m", "long_term_var_m2",
                            "flight_distance_m", "reliability", "no_fix_fraction", "crlb_m",
                            "crlb_flight_distance_m", "crlb_unknown_pl0_m", "crlb_3d_m"}
    assert "flight-distance limit" in r.stdout
    with (out / "rmse_curves.csv").open() as f:
        curves = list(csv.DictReader(f))
    assert len(curves) == 2 * (len(PAPER_STRATEGIES) + 1) * 2 * 121
    for name in ("fig4_fixed_target_srl_vs_drl.png", "fig5_grid_rmse.png",
                 "fig6_long_term_rmse_cdf.png"):
        assert (out / name).stat().st_size > 10_000


@pytest.mark.parametrize(
    ("strategy_line", "flag", "expected"),
    [
        # the mission's own strategy joins the default set; "all" is every registered one
        ("  strategy: HYBRID", (), [*PAPER_STRATEGIES, "ML", "HYBRID"]),
        ("  strategy: CUM", ("--strategies", "all"), list(STRATEGIES)),
    ],
)
def test_simulate_strategy_sets(tmp_path: Path, strategy_line: str, flag: tuple[str, ...],
                                expected: list[str]) -> None:
    mission = tmp_path / "m.yaml"
    mission.write_text((REPO / "missions/paper.yaml").read_text().replace(
        "  strategy: CUM", strategy_line))
    r = companion("simulate", str(mission), "--trials", "2", "--grid", "2", "--targets", "grid",
                  "--references", "DRL", "--no-figures", "--out", str(tmp_path / "o"), *flag)
    assert r.returncode == 0, r.stderr
    with (tmp_path / "o" / "summary.csv").open() as f:
        assert [row["strategy"] for row in csv.DictReader(f)] == expected


@pytest.mark.parametrize(
    ("mission_text", "expected"),
    [
        ("origin: {lat_deg: 1, lon_deg: 2}\nradio: {shadowing_sigma_db: -2}\n",
         "ConfigError: radio.shadowing_sigma_db: must be >= 0"),
        ("origin: {lat_deg: 1, lon_deg: 2}\nflight: {altitud_m: 10}\n",
         "ConfigError: flight.altitud_m: unknown key"),
        ("origin: {lat_deg: 1, lon_deg: 2\n", "invalid YAML"),
    ],
)
def test_bad_mission_is_one_line_exit_2(tmp_path: Path, mission_text: str, expected: str) -> None:
    p = tmp_path / "bad.yaml"
    p.write_text(mission_text)
    r = companion("simulate", str(p), "--out", str(tmp_path / "o"))
    assert r.returncode == 2
    assert expected in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
    assert "Traceback" not in r.stderr


@pytest.mark.parametrize(
    ("args", "expected"),
    [
        (["--sigma", "-1"], "radio.shadowing_sigma_db: must be >= 0"),
        (["--strategies", "CUM,NOPE"], "--strategies: unknown 'NOPE' (use 'all' or a list of"),
        (["--strategies", "CUM,MLCH"], "--strategies: unknown 'MLCH'; did you mean 'ML-CH'?"),
        (["--trials", "0"], "simulation.trials: must be >= 1"),
    ],
)
def test_bad_option_is_one_line_exit_2(tmp_path: Path, args: list[str], expected: str) -> None:
    r = companion("simulate", "missions/paper.yaml", "--out", str(tmp_path / "o"), *args)
    assert r.returncode == 2
    assert expected in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1


def test_record_iq_needs_a_driver_with_iq(tmp_path: Path) -> None:
    r = companion("fly", "missions/paper.yaml", "--record-iq", str(tmp_path / "iq"),
                  "--log", str(tmp_path / "f.jsonl"))
    assert r.returncode == 2
    assert "ConfigError: --record-iq: the SimulatedRadio driver has no IQ" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "f.jsonl").exists()


@pytest.mark.parametrize(("value", "expected"), [
    ("mlch", "--strategy: unknown 'mlch'; did you mean 'ML-CH'? (name one of CON,"),
    ("all", "--strategy: name one of CON, CON-I"),
    ("CUM,ML", "--strategy: name one of CON, CON-I"),
])
def test_fly_strategy_is_one_line_however_it_is_wrong(value: str, expected: str) -> None:
    r = companion("fly", "missions/paper.yaml", "--strategy", value,
                  "--connect", "udpin://127.0.0.1:9")
    assert r.returncode == 2
    assert expected in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1


@pytest.mark.parametrize(("args", "expected"), [
    (["--sitl-stub", "--speedup", "0"], "ConfigError: --speedup: must be 1 to 100, got 0"),
    (["--sitl-stub", "--speedup", "500"], "ConfigError: --speedup: must be 1 to 100, got 500"),
    (["--speedup", "5"], "ConfigError: --speedup: only with --sitl-stub"),
    (["--connect", "foo://bar"], "ConfigError: --connect: 'foo://bar' is not a connection URL; "
                                 "use one of: udpin://HOST:PORT"),
    (["--connect", "udpin://0.0.0.0:99999"], "is not a connection URL"),
    (["--connect", "serial:///dev/ttyUSB0"], "serial:///dev/ttyUSB0:57600"),
    # an explicit --connect, even the default's URL, is not ignored beside the stub
    (["--sitl-stub", "--connect", "udpin://0.0.0.0:14540"],
     "ConfigError: --connect: not with --sitl-stub, which flies a stub of its own on a free "
     "port: drop --connect udpin://0.0.0.0:14540 to rehearse, or drop --sitl-stub to fly that "
     "vehicle"),
])
def test_fly_refuses_bad_flags_at_once_in_one_line(args: list[str], expected: str) -> None:
    """Before any connection is tried or stub started (each returns well inside the 30 s
    connect wait; nothing on stdout)."""
    r = companion("fly", "missions/paper.yaml", *args)
    assert r.returncode == 2
    assert expected in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
    assert r.stdout == ""


SOAPY_MISSION = """\
name: soapy
origin: {lat_deg: 35.7275, lon_deg: -78.696, alt_m: 0}
radio:
  driver: soapy
  options: {center_hz: 915000000, sample_rate_hz: 1000000, bandwidth_hz: 200000}
"""


SOAPY_OPEN_FAILS = (
    ("ReceiverError: SoapySDR device", 1) if importlib.util.find_spec("SoapySDR") is not None
    else ("ConfigError: radio.driver: the soapy driver needs the SoapySDR", 2))
"""How building the soapy driver fails here: no device behind Debian's bindings (CI installs
them), or no bindings at all."""


@pytest.mark.parametrize(("mission", "expected", "code"), [
    (None, "ConfigError: radio.options.bandwidth_hz: required", 2),
    # the options are right: building the driver opens the device, which cannot open here
    (SOAPY_MISSION, *SOAPY_OPEN_FAILS),
], ids=["paper.yaml", "soapy-options"])
def test_fly_sitl_stub_with_a_radio_that_cannot_open_is_one_line(
        tmp_path: Path, mission: str | None, expected: str, code: int) -> None:
    """The radio is built before the stub starts: its error is the only line (no stub killed
    mid-import spraying Python's fatal-error traceback), and no field log is begun."""
    path = REPO / "missions" / "paper.yaml"
    if mission is not None:
        path = tmp_path / "soapy.yaml"
        path.write_text(mission)
    r = companion("fly", str(path), "--sitl-stub", "--radio", "soapy",
                  "--log", str(tmp_path / "f.jsonl"))
    assert r.returncode == code
    assert r.stderr.splitlines() == [r.stderr.strip()]
    assert r.stderr.startswith(expected)
    assert r.stdout == ""
    assert not (tmp_path / "f.jsonl").exists()


def test_fly_refuses_an_existing_field_log_before_anything_starts(tmp_path: Path) -> None:
    """Not a FileExistsError traceback once the vehicle is ready; the old log is untouched."""
    log = tmp_path / "f.jsonl"
    log.write_text("an earlier flight\n")
    r = companion("fly", "missions/paper.yaml", "--sitl-stub", "--log", str(log))
    assert r.returncode == 2
    assert r.stderr.splitlines() == [f"ConfigError: --log: {log} exists and a field log is "
                                     "never overwritten: name a new file"]
    assert r.stdout == ""
    assert log.read_text() == "an earlier flight\n"


@pytest.mark.parametrize("url", ["udpin://0.0.0.0:14540", "udpout://10.0.0.2:14550",
                                 "tcpout://127.0.0.1:5760", "tcpin://0.0.0.0:5760",
                                 "serial:///dev/ttyACM0:57600", "serialflow:///dev/ttyS1:921600"])
def test_the_usual_connection_urls_are_accepted(url: str) -> None:
    assert check_connection_url(url) == url


def test_a_refused_connection_is_one_line_within_the_connect_timeout() -> None:
    """Nothing listens on the port: MAVSDK's repeated 'Connection refused' lines are said once,
    counted, in the one VehicleError line, after --connect-timeout."""
    port = free_udp_port()  # a TCP port nothing listens on either
    r = companion("fly", "missions/paper.yaml", "--connect", f"tcpout://127.0.0.1:{port}",
                  "--connect-timeout", "2")
    assert r.returncode == 3
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, lines
    assert lines[0].startswith(f"VehicleError: no autopilot answered on tcpout://127.0.0.1:"
                               f"{port} within 2 s")
    assert "Connection refused" in lines[0]
    assert r.stdout.splitlines()[0] == f"connecting to tcpout://127.0.0.1:{port} (up to 2 s)"
