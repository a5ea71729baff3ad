"""How ``companion analyze FLIGHT.csv`` scales with the log: rows, bins, seconds and peak memory
at about 5,000, 20,000 and 108,000 rows (a one-hour log at 30 Hz), against a plain scipy fit of
the same rows measured in the same run. Prints figures, not a test.

    python benchmarks/analyze_scale.py [--sizes 5k,20k,108k] [--smoke]

Each CSV comes from ``companion.analysis.synthetic`` (30 Hz lawnmower, n = 4, 7 dB shadowing
correlated over 30 m, 10 % lost, 30 % below quality 0.5) and is analysed as a team would,
``companion analyze CSV --min-quality 0.5`` in a fresh process (every strategy, figures and
report). The baseline, also a fresh process, reads the same CSV with the csv module, keeps the
rows of quality >= 0.5, and fits (east, north, A, n) of RSSI = A - 10 n log10(d) by
``scipy.optimize.least_squares`` with the soft-L1 loss: one robust fit, no binning, no
strategies, no uncertainty, no figures -- what a one-off script would do. Issue 24's goals:
< 15 s at 20,000 rows, < 60 s and < 1 GB at 108,000, cost linear in the rows.
"""

from __future__ import annotations

import argparse
import csv
import math
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

SIZES = {  # survey (width = height, m), track spacing (m), emitter ENU (m)
    "5k": (200.0, 40.0, (120.0, 90.0, 0.0)),
    "20k": (400.0, 40.0, (260.0, 170.0, 0.0)),
    "108k": (1200.0, 57.0, (700.0, 500.0, 0.0)),
}


def _run(argv: list[str]) -> tuple[float, float, str]:
    """Wall seconds, peak resident MB and stdout of a child process."""
    started = time.perf_counter()
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    assert proc.stdout is not None
    out = proc.stdout.read()
    _, status, usage = os.wait4(proc.pid, 0)
    proc.returncode = os.waitstatus_to_exitcode(status)
    seconds = time.perf_counter() - started
    if proc.returncode != 0:
        raise SystemExit(f"{argv[:4]} failed ({proc.returncode}):\n{out[-2000:]}")
    return seconds, usage.ru_maxrss / 1024.0, out


def baseline(path: Path) -> None:
    """The one-off script: a soft-L1 least-squares fit of position, A and n over the rows."""
    import numpy as np
    import pymap3d
    from scipy.optimize import least_squares

    rows = []
    with path.open(newline="", encoding="utf-8") as f:
        for r in csv.DictReader(f):
            if r["rssi_db"] and float(r["quality"]) >= 0.5:
                rows.append((float(r["lat"]), float(r["lon"]), float(r["alt"]),
                             float(r["rssi_db"])))
    data = np.array(rows)
    lat0, lon0, alt0 = data[0, :3]
    e, n, u = pymap3d.geodetic2enu(data[:, 0], data[:, 1], data[:, 2], lat0, lon0, alt0)
    rssi = data[:, 3]
    start = [float(np.mean(e)), float(np.mean(n)), float(rssi.max()), 2.0]

    def residual(p: np.ndarray) -> np.ndarray:
        d = np.sqrt((e - p[0]) ** 2 + (n - p[1]) ** 2 + u**2) + 1e-3
        return rssi - (p[2] - 10.0 * p[3] * np.log10(d))

    fit = least_squares(residual, start, loss="soft_l1", f_scale=5.0)
    print(f"baseline fit: east {fit.x[0]:.1f} north {fit.x[1]:.1f} A {fit.x[2]:.1f} "
          f"n {fit.x[3]:.2f} over {len(rssi)} rows")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--sizes", default="5k,20k,108k")
    p.add_argument("--baseline", type=Path, help=argparse.SUPPRESS)
    p.add_argument("--smoke", action="store_true", help="the smallest log only, to check it runs")
    args = p.parse_args()
    if args.baseline:
        baseline(args.baseline)
        return
    from companion.analysis.synthetic import write_flight_csv

    print("rows     bins   analyze s   peak MB   baseline s   ratio   s per 1,000 rows")
    with tempfile.TemporaryDirectory() as tmp:
        for size in ("5k",) if args.smoke else args.sizes.split(","):
            side, spacing, target = SIZES[size]
            path = Path(tmp) / f"flight{size}.csv"
            flight = write_flight_csv(path, width_m=side, height_m=side, spacing_m=spacing,
                                      target_enu_m=target)
            seconds, peak_mb, out = _run(
                [sys.executable, "-m", "companion.cli", "analyze", str(path), "--min-quality",
                 "0.5", "-q", "--out", str(Path(tmp) / f"out{size}")])
            bins = re.search(r"readings in (\d+) bins", out)
            base_s, _, _ = _run([sys.executable, __file__, "--baseline", str(path)])
            print(f"{flight.rows:7,d} {int(bins.group(1)) if bins else math.nan:6} "
                  f"{seconds:10.1f} {peak_mb:9.0f} {base_s:12.1f} {seconds / base_s:7.1f} "
                  f"{1000 * seconds / flight.rows:12.2f}")


if __name__ == "__main__":
    main()
