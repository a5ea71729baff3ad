"""`companion fly` as a real process against a separately started sitl_stub: killed with
SIGKILL mid-flight, and stopped with Ctrl-C (SIGINT)."""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest

from companion.fieldlog import read_field_log
from companion.flight.stub_process import StubProcess

pytestmark = pytest.mark.sitl

REPO = Path(__file__).resolve().parents[2]
WAIT_S = 90.0


def _start_fly(url: str, log_path: Path) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-m", "companion.cli", "fly", "missions/paper.yaml", "--connect", url,
         "--log", str(log_path)],
        cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)


def _wait_for_measurements(log_path: Path, count: int, proc: subprocess.Popen[str]) -> None:
    """Wait (bounded) until the log on disk holds ``count`` measurement lines."""
    deadline = time.monotonic() + WAIT_S
    while time.monotonic() < deadline:
        if log_path.exists() and log_path.read_text().count('"kind":"measurement"') >= count:
            return
        assert proc.poll() is None, proc.stderr.read() if proc.stderr else ""
        time.sleep(0.1)
    raise AssertionError(f"fewer than {count} measurements after {WAIT_S} s")


@contextmanager
def _flying(log_path: Path, measurements: int) -> Iterator[subprocess.Popen[str]]:
    """A stub and `companion fly` against it, once the log holds ``measurements``."""
    with StubProcess(35.7275, -78.6960, 0.0, speedup=10) as stub, \
            _start_fly(stub.url, log_path) as proc:
        _wait_for_measurements(log_path, measurements, proc)
        yield proc


def test_sigkill_mid_flight_leaves_a_readable_log(tmp_path: Path) -> None:
    log_path = tmp_path / "killed.jsonl"
    with _flying(log_path, 20) as proc:
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
    log = read_field_log(log_path)
    assert len(log.measurements) >= 20
    assert [m.waypoint_index for m in log.measurements] == list(range(len(log.measurements)))
    assert log.damaged_lines <= 1


def test_ctrl_c_stops_cleanly_with_a_final_event(tmp_path: Path) -> None:
    log_path = tmp_path / "stopped.jsonl"
    with _flying(log_path, 10) as proc:
        proc.send_signal(signal.SIGINT)
        _, stderr = proc.communicate(timeout=30)
    assert proc.returncode == 130
    assert stderr.strip().splitlines()[-1] == "interrupted"
    assert "Traceback" not in stderr
    log = read_field_log(log_path)
    assert log.damaged_lines == 0
    assert log.events[-1].name == "stopped"
