"""Real PX4 v1.16 SITL (SIH quadrotor, headless) for the flight tests and
benchmarks/real_autopilot.py: started from the prebuilt copy beside the repository
(``../shared/px4-sitl``, or ``$PX4_SITL_DIR``; never part of the project), one fresh instance
per flight.

A plain clone has no ``../shared``: :data:`MISSING` then says so in one line, for a skip.
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import time
from pathlib import Path
from types import TracebackType

REPO_ROOT = Path(__file__).resolve().parents[2]
PX4_SITL_DIR = Path(os.environ.get("PX4_SITL_DIR", REPO_ROOT.parent / "shared" / "px4-sitl"))
LAUNCHER = PX4_SITL_DIR / "run-px4-sitl"
MISSING = (None if LAUNCHER.exists() else
           f"NO PX4 SITL: {PX4_SITL_DIR} is absent (a plain clone; set PX4_SITL_DIR to a "
           f"prebuilt PX4 v1.16 SIH with its run-px4-sitl)")
"""Why real PX4 cannot fly here, in one line; None where it can."""

API_PORT = 14540
"""PX4 instance N sends its MAVSDK (onboard) link to 127.0.0.1:API_PORT + N."""
START_TIMEOUT_S = 90.0
STOP_TIMEOUT_S = 5.0


def _free_instance() -> int:
    """The lowest PX4 instance whose MAVSDK port on 127.0.0.1 nothing holds now."""
    for instance in range(10):
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
            try:
                sock.bind(("127.0.0.1", API_PORT + instance))
            except OSError:
                continue
            return instance
    raise RuntimeError(f"UDP ports {API_PORT}-{API_PORT + 9} are all taken")


class Px4Sitl:
    """``with Px4Sitl(run_dir, speed=10) as px4:`` a fresh PX4 instance at ``home`` (WGS84
    degrees, metres AMSL) running ``speed`` times real time; ``px4.url`` is MAVSDK's URL and
    ``px4.log_path`` its console log. Stopped (SIGTERM, then SIGKILL) on exit."""

    def __init__(self, run_dir: Path, *, speed: float = 10.0,
                 home: tuple[float, float, float] = (35.7275, -78.696, 0.0)) -> None:
        self.run_dir, self.speed, self.home = run_dir, speed, home
        self.instance = _free_instance()
        self.url = f"udpin://127.0.0.1:{API_PORT + self.instance}"
        self.log_path = run_dir / f"instance{self.instance}" / "px4.log"
        self.pid: int | None = None

    def __enter__(self) -> Px4Sitl:
        if MISSING:
            raise RuntimeError(MISSING)
        lat, lon, alt = self.home
        done = subprocess.run(
            [str(LAUNCHER), str(self.run_dir), f"{self.speed:g}", f"{lat}", f"{lon}", f"{alt}",
             str(self.instance)], capture_output=True, text=True, timeout=START_TIMEOUT_S,
            check=False)
        words = done.stdout.split()
        if done.returncode != 0 or len(words) < 4 or words[0] != "pid":
            raise RuntimeError(f"run-px4-sitl failed ({done.returncode}): "
                               f"{(done.stderr or done.stdout).strip()[-500:]}")
        self.pid = int(words[1])
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        pid, self.pid = self.pid, None
        if pid is None:
            return
        try:
            os.kill(pid, signal.SIGTERM)
            deadline = time.monotonic() + STOP_TIMEOUT_S
            while time.monotonic() < deadline and _running(pid):
                time.sleep(0.1)
            if _running(pid):
                os.kill(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass


def _running(pid: int) -> bool:
    """Whether process ``pid`` still runs (not gone, not a zombie left for its parent)."""
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (FileNotFoundError, IndexError):
        return False
    return state != "Z"
