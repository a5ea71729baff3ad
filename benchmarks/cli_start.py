"""How long the command line takes to answer ``--help`` (issue 24's goal: < 0.3 s), against a
bare interpreter start measured in the same run, pair by pair. Prints figures, not a test.

    python benchmarks/cli_start.py [--repeats 7] [--smoke]

The console script beside this interpreter is run (``companion``, as pip installs it; else
``python -m companion.cli``), each command's help in turn alternated with ``python -c pass``;
the medians and the difference are printed.
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import time
from pathlib import Path

from companion.cli import command_modules

GOAL_S = 0.3


def _seconds(argv: list[str]) -> float:
    started = time.perf_counter()
    subprocess.run(argv, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, check=True)
    return time.perf_counter() - started


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--repeats", type=int, default=7)
    p.add_argument("--smoke", action="store_true", help="one pair of two commands, to check "
                                                        "it runs")
    args = p.parse_args()
    commands = ("", "fly") if args.smoke else ("", *(m.NAME for m in command_modules()))
    repeats = 1 if args.smoke else args.repeats
    script = Path(sys.executable).parent / "companion"
    cli = [str(script)] if script.exists() else [sys.executable, "-m", "companion.cli"]
    bare = [sys.executable, "-c", "pass"]
    print(f"{' '.join(cli)} COMMAND --help, median of {repeats}, against {' '.join(bare)}")
    worst = 0.0
    for command in commands:
        argv = [*cli, *([command] if command else []), "--help"]
        help_s, bare_s = [], []
        for _ in range(repeats):
            help_s.append(_seconds(argv))
            bare_s.append(_seconds(bare))
        h, b = statistics.median(help_s), statistics.median(bare_s)
        worst = max(worst, h)
        print(f"  {command or '(none)':10s} {h:6.3f} s   bare interpreter {b:6.3f} s   "
              f"the command line's own {h - b:6.3f} s")
    print(f"slowest {worst:.3f} s   goal < {GOAL_S} s: {'meets' if worst < GOAL_S else 'MISSES'}")


if __name__ == "__main__":
    main()
