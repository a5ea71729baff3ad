"""CI's closing lines: the ten slowest tests of .ci/run's pytest runs (their JUnit XML reports)
and the wall seconds of each step, slowest first.

    python3 .ci/slowest.py REPORTS_DIR     # main.xml, loaded.xml (if run), steps
"""

from __future__ import annotations

import sys
import xml.etree.ElementTree as ET
from pathlib import Path


def main(reports: Path) -> None:
    tests: list[tuple[float, str]] = []
    for xml in sorted(reports.glob("*.xml")):
        for case in ET.parse(xml).iter("testcase"):
            name = f"{case.get('classname', '')}::{case.get('name', '')}"
            tests.append((float(case.get("time", 0.0)), f"{xml.stem}: {name}"))
    print("== the ten slowest tests (seconds)")
    for seconds, name in sorted(tests, reverse=True)[:10]:
        print(f"{seconds:8.1f}  {name}")
    steps = [line.rsplit(" ", 1) for line in (reports / "steps").read_text().splitlines()]
    print("== the steps (seconds)")
    for name, seconds in sorted(steps, key=lambda s: -int(s[1])):
        print(f"{int(seconds):8d}  {name}")
    print(f"{sum(int(s) for _, s in steps):8d}  in all, after the install and the checks")


if __name__ == "__main__":
    main(Path(sys.argv[1]))
