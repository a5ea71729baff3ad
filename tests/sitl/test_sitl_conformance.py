"""The shared conformance flight (which real PX4 SITL passes unchanged) against the CLI stub."""

from __future__ import annotations

import subprocess
import sys

import pytest
from sitl_helpers import CONFORMANCE_SCRIPT, stub_process

pytestmark = pytest.mark.sitl


@pytest.mark.skipif(not CONFORMANCE_SCRIPT.exists(), reason=f"{CONFORMANCE_SCRIPT} not found")
def test_conformance_flight_passes(port, tmp_path):
    with stub_process(
        tmp_path / "stub.log",
        "--autopilot",
        "px4",
        "--connect",
        f"udpout:127.0.0.1:{port}",
        "--speedup",
        "20",
    ):
        result = subprocess.run(
            [
                sys.executable,
                str(CONFORMANCE_SCRIPT),
                "--url",
                f"udpin://127.0.0.1:{port}",
                "--connect-timeout",
                "10",
                "--health-timeout",
                "20",
                "--mission-timeout",
                "60",
                "--land-timeout",
                "60",
            ],
            capture_output=True,
            text=True,
            timeout=150,
            check=False,
        )
    assert result.returncode == 0, result.stdout + result.stderr
    assert "landed + disarmed" in result.stdout
    assert "mission finished: progress 5/5" in result.stdout
