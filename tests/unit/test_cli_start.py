"""`companion --help` and every `companion COMMAND --help` answer without importing the
numerical stack or the MAVLink libraries (numpy, scipy, numba, pydantic, pymavlink, mavsdk,
yaml): what makes the help take a second and a half instead of a blink. Each in a fresh real
interpreter, as a user types it; the times themselves are printed by benchmarks/cli_start.py."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
HEAVY = ("numpy", "scipy", "numba", "pydantic", "pymavlink", "mavsdk", "yaml", "matplotlib")
COMMANDS = ("analyze", "calibrate", "fly", "keygen", "plan", "radio", "radios", "signing",
            "simulate", "sweep", "view")

PROBE = """
import json, sys
from companion.cli import main
try:
    main(sys.argv[1:])
except SystemExit:
    pass
print(json.dumps(sorted(m for m in {heavy!r} if m in sys.modules)), file=sys.stderr)
"""


def _help(*args: str) -> tuple[str, list[str]]:
    r = subprocess.run([sys.executable, "-c", PROBE.format(heavy=HEAVY), *args, "--help"],
                       cwd=REPO, capture_output=True, text=True, timeout=60)
    return r.stdout, json.loads(r.stderr.strip().splitlines()[-1])


def test_the_commands_are_the_ones_listed() -> None:
    out, _ = _help()
    listed = out.split("{", 1)[1].split("}", 1)[0].split(",")
    assert tuple(listed) == COMMANDS


@pytest.mark.parametrize("command", ["", *COMMANDS])
def test_help_imports_nothing_heavy(command: str) -> None:
    out, heavy = _help(*([command] if command else []))
    assert "usage: companion" in out
    assert heavy == []


def test_version_is_the_installed_one_and_imports_nothing_heavy() -> None:
    from importlib.metadata import version

    r = subprocess.run([sys.executable, "-c", PROBE.format(heavy=HEAVY), "--version"],
                       cwd=REPO, capture_output=True, text=True, timeout=60)
    assert r.stdout.strip() == f"companion {version('sssl-companion')}"
    assert json.loads(r.stderr.strip().splitlines()[-1]) == []
