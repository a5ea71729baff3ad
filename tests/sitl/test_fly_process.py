"""`companion fly` as a real process against a separately started sitl_stub: killed with
SIGKILL mid-flight, and stopped with Ctrl-C (SIGINT) to it alone or, as a terminal does, to its
whole process group; and the stub process stopped while it starts."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import IO

import psutil
import pytest

from companion.fieldlog import FieldLog, read_field_log
from companion.flight.stub_process import StubProcess
from companion.link.key_file import generate_key, write_key_file

pytestmark = pytest.mark.sitl

REPO = Path(__file__).resolve().parents[2]
WAIT_S = 90.0


def _start_fly(url: str, log_path: Path,
               stdout: IO[str] | int = subprocess.DEVNULL) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-m", "companion.cli", "fly", "missions/paper.yaml", "--connect", url,
         "--log", str(log_path)],
        cwd=REPO, stdout=stdout, stderr=subprocess.PIPE, text=True)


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
def _flying(log_path: Path, measurements: int,
            stdout: IO[str] | int = subprocess.DEVNULL) -> Iterator[subprocess.Popen[str]]:
    """A stub and `companion fly` against it, once the log holds ``measurements``."""
    with StubProcess(35.7275, -78.6960, 0.0, speedup=10) as stub, \
            _start_fly(stub.url, log_path, stdout) as proc:
        _wait_for_measurements(log_path, measurements, proc)
        yield proc


def _assert_interrupted_summary(stdout: str, log: FieldLog) -> None:
    """The end block of an interrupted flight: the field log, the measurements it holds and
    the primary's result after the last of them that got its estimates."""
    block = stdout[stdout.index(f"field log: {log.path}"):].splitlines()
    assert block[1] == f"measurements: {len(log.measurements)} of 121 waypoints"
    assert block[2].startswith("threshold ")
    assert block[3].startswith("Emitter: ")
    estimated = max(e.measurement_index for e in log.estimates) + 1
    assert block[4].startswith(f"  CUM/DRL, {estimated} measurements, ")
    assert estimated in (len(log.measurements), len(log.measurements) - 1)


def test_sigkill_mid_flight_leaves_a_readable_log(tmp_path: Path) -> None:
    log_path = tmp_path / "killed.jsonl"
    with _flying(log_path, 20) as proc:
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
    log = read_field_log(log_path)
    assert len(log.measurements) >= 20
    assert [m.waypoint_index for m in log.measurements] == list(range(len(log.measurements)))
    assert log.damaged_lines <= 1


def test_ctrl_c_stops_cleanly_with_a_final_event_and_the_result_so_far(tmp_path: Path) -> None:
    log_path = tmp_path / "stopped.jsonl"
    with (tmp_path / "stdout").open("w+") as out:
        with _flying(log_path, 10, out) as proc:
            proc.send_signal(signal.SIGINT)
            _, stderr = proc.communicate(timeout=30)
        out.seek(0)
        stdout = out.read()
    assert proc.returncode == 130
    assert stderr.splitlines() == ["interrupted"]
    log = read_field_log(log_path)
    assert log.damaged_lines == 0
    assert log.events[-1].name == "stopped"
    _assert_interrupted_summary(stdout, log)


def _children(pid: int) -> list[psutil.Process]:
    return psutil.Process(pid).children(recursive=True)


def _kind(child: psutil.Process) -> str:
    """What a child of `fly` is, by its command line (multiprocessing's resource tracker,
    which the estimators' spawned worker brings, is one of the estimators')."""
    line = " ".join(child.cmdline())
    for needle, kind in (("sitl_stub", "stub"), ("companion.link.relay", "relay"),
                         ("resource_tracker", "tracker"), ("multiprocessing", "estimators")):
        if needle in line:
            return kind
    return line


def test_ctrl_c_at_the_terminal_stops_a_signed_stub_flight_in_order(tmp_path: Path) -> None:
    """A terminal's Ctrl-C goes to the whole foreground process group: `fly --sitl-stub
    --signing-key` alone gets it, logs its end and stops the relay and the stub itself; none
    of them prints a line of its own and none is left running."""
    log_path = tmp_path / "f.jsonl"
    key = write_key_file(tmp_path / "uav.key", generate_key())
    with (tmp_path / "stdout").open("w+") as out:
        with subprocess.Popen(
                [sys.executable, "-m", "companion.cli", "fly", "missions/paper.yaml",
                 "--sitl-stub", "--speedup", "10", "--signing-key", str(key),
                 "--log", str(log_path)],
                cwd=REPO, stdout=out, stderr=subprocess.PIPE, text=True,
                start_new_session=True) as proc:  # a shell job: its own process group
            _wait_for_measurements(log_path, 5, proc)
            children = _children(proc.pid)
            # the relay, the stub, the estimators' worker (and multiprocessing's tracker)
            kinds = sorted(_kind(c) for c in children)
            assert [k for k in kinds if k != "tracker"] == ["estimators", "relay", "stub"], kinds
            os.killpg(proc.pid, signal.SIGINT)
            _, stderr = proc.communicate(timeout=30)
        out.seek(0)
        stdout = out.read()
    assert proc.returncode == 130
    assert stderr.splitlines() == ["interrupted"]
    assert not [c for c in children if c.is_running() and c.status() != psutil.STATUS_ZOMBIE]
    log = read_field_log(log_path)
    assert log.damaged_lines == 0
    assert log.events[-1].name == "stopped"
    _assert_interrupted_summary(stdout, log)


def test_a_stub_stopped_while_it_starts_ends_silently() -> None:
    """StubProcess's stop at moments all through the stub's start (its interpreter's set-up,
    its imports, its loop starting; a flight that fails at once): no Python fatal-error
    traceback or KeyboardInterrupt from the child, whenever it comes."""
    code = ("import time\n"
            "from companion.flight.stub_process import StubProcess\n"
            "for i in range(10):\n"
            "    with StubProcess(35.7275, -78.696, 0.0):\n"
            "        time.sleep(i * 0.1)  # the moment of the stop, not a wait for anything\n")
    r = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 0
    assert r.stderr == ""


STOPS = 10
"""Ctrl-Cs, 0.1 s apart more each, through a child's start."""
STUB_PARENT = """\
import sys, time
from companion.flight.stub_process import StubProcess
while sys.stdin.readline():
    try:
        with StubProcess(35.7275, -78.696, 0.0):
            print("started", flush=True)
            time.sleep(3600)
    except KeyboardInterrupt:
        print("stopped", flush=True)
"""
RELAY_PARENT = """\
import asyncio
from companion.link.process import SigningRelay
import sys
async def relay():
    print("started", flush=True)
    async with SigningRelay("udpin://127.0.0.1:0", {key!r}):
        await asyncio.sleep(3600)
while sys.stdin.readline():
    try:
        asyncio.run(relay())
    except KeyboardInterrupt:
        print("stopped", flush=True)
"""


@pytest.mark.parametrize("parent", [STUB_PARENT, RELAY_PARENT], ids=["stub", "relay"])
def test_ctrl_c_at_the_terminal_while_a_child_starts_is_silent(tmp_path: Path,
                                                               parent: str) -> None:
    """A terminal's Ctrl-C reaches the companion's process group, not its stub or relay (their
    own groups): the companion stops them, silently however early in their start (a SIGINT
    there would interrupt their imports and print Python's traceback), and none is left."""
    key = write_key_file(tmp_path / "uav.key", generate_key())
    proc = subprocess.Popen([sys.executable, "-c", parent.format(key=str(key))], cwd=REPO,
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)
    assert proc.stdin is not None
    assert proc.stdout is not None
    try:
        for i in range(STOPS):
            proc.stdin.write("start\n")  # one child at a time
            proc.stdin.flush()
            assert proc.stdout.readline() == "started\n"
            time.sleep(i * 0.1)  # the moment of the Ctrl-C, not a wait for anything
            os.killpg(proc.pid, signal.SIGINT)
            assert proc.stdout.readline() == "stopped\n"
            assert not _children(proc.pid)
        _, stderr = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            for child in _children(proc.pid):
                child.kill()
            proc.kill()
            proc.wait()
    assert proc.returncode == 0
    assert stderr == ""
