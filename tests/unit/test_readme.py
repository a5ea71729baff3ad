"""Every `companion ...` command README.md gives parses with the real command line, names files
that exist (or the copy the README tells the reader to make), and the cheap ones run as written;
every page it links to exists; and it stays a guide of at most 150 lines. The stub flight of its
first command is flown by tests/sitl/test_fly_result.py."""

from __future__ import annotations

import re
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from companion.cli import build_parser

REPO = Path(__file__).resolve().parents[2]
README = (REPO / "README.md").read_text()
GUIDE = README.split("## Reference", 1)[0]  # the reference table names commands, it runs none
COPY = re.search(r"`cp (missions/\S+\.yaml) (missions/\S+\.yaml)`", GUIDE)


def _commands() -> list[str]:
    """The `companion` command lines of the guide: inline code and shell blocks."""
    found = re.findall(r"`(companion [^`]+)`", GUIDE)
    for block in re.findall(r"```sh\n(.*?)```", GUIDE, flags=re.S):
        for line in block.replace("\\\n", " ").splitlines():
            found += [part.strip() for part in line.split("#")[0].split("&&")
                      if part.strip().startswith("companion ")]
    return found


COMMANDS = _commands()


def test_the_readme_is_a_guide_of_at_most_150_lines() -> None:
    assert len(README.splitlines()) <= 150
    assert len(COMMANDS) >= 10


@pytest.mark.parametrize("command", COMMANDS)
def test_every_command_parses_and_names_files_that_exist(command: str) -> None:
    args = shlex.split(command)[1:]
    if "--help" not in args:
        build_parser().parse_args(args)  # an unknown option or choice exits 2 here
    copied = COPY.group(2) if COPY else None
    for token in args:
        if token.startswith("missions/") and token != copied:
            assert (REPO / token).is_file(), f"{command}: {token} does not exist"


def test_every_linked_page_exists() -> None:
    for target in re.findall(r"\]\(([^)#]+)\)", README):
        if not target.startswith("http"):
            assert (REPO / target).exists(), target


def test_the_copy_and_the_plan_run_as_written(tmp_path: Path) -> None:
    """The mission copy of step 2 and `companion plan` on it, in a fresh directory."""
    assert COPY is not None
    (tmp_path / "missions").mkdir()
    shutil.copy(REPO / COPY.group(1), tmp_path / COPY.group(2))
    (plan,) = [c for c in COMMANDS if c.startswith("companion plan")]
    r = subprocess.run([sys.executable, "-m", "companion.cli", *shlex.split(plan)[1:]],
                       cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert "waypoints" in r.stdout
    assert list((tmp_path / "out" / "plan").glob("*.plan"))


def test_radios_runs_as_written() -> None:
    radios = next(c for c in COMMANDS if c == "companion radios")
    r = subprocess.run([sys.executable, "-m", "companion.cli", *shlex.split(radios)[1:]],
                       cwd=REPO, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert "simulated" in r.stdout
