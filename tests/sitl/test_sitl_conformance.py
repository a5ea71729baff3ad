"""Conformance flights as independent MAVSDK client processes against the CLI stub: the
project's own (conformance_flight.py) and, where it is present, the shared one that real PX4
SITL passes unchanged.

Only the PX4 personality: MAVSDK's Mission plugin cannot download an ArduPilot mission (item 0
is home, in MAV_FRAME_GLOBAL), so ArduPilot needs the MissionRaw flow of
test_sitl_ardupilot_mission.py.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
from sitl_helpers import CONFORMANCE_SCRIPT, stub_process

pytestmark = pytest.mark.sitl

OWN_SCRIPT = Path(__file__).with_name("conformance_flight.py")
TIMEOUT_ARGS_S = (
    "--connect-timeout",
    "10",
    "--health-timeout",
    "20",
    "--mission-timeout",
    "60",
    "--land-timeout",
    "60",
)


def fly_against_px4_stub(script: Path, port: int, tmp_path: Path) -> subprocess.CompletedProcess:
    """Run ``script`` listening on ``port`` while a PX4 CLI stub at 20x sends there."""
    with stub_process(
        tmp_path / "stub.log",
        "--autopilot",
        "px4",
        "--connect",
        f"udpout:127.0.0.1:{port}",
        "--speedup",
        "20",
    ):
        return subprocess.run(
            [sys.executable, str(script), "--url", f"udpin://127.0.0.1:{port}", *TIMEOUT_ARGS_S],
            capture_output=True,
            text=True,
            timeout=150,
            check=False,
        )


def test_own_conformance_flight_passes(port, tmp_path):
    result = fly_against_px4_stub(OWN_SCRIPT, port, tmp_path)
    assert result.returncode == 0, result.stdout + result.stderr
    assert "mission finished: progress 5/5" in result.stdout
    assert "landed and disarmed" in result.stdout


@pytest.mark.skipif(not CONFORMANCE_SCRIPT.exists(), reason=f"{CONFORMANCE_SCRIPT} not found")
def test_shared_conformance_flight_passes(port, tmp_path):
    result = fly_against_px4_stub(CONFORMANCE_SCRIPT, port, tmp_path)
    assert result.returncode == 0, result.stdout + result.stderr
    assert "landed + disarmed" in result.stdout
    assert "mission finished: progress 5/5" in result.stdout
