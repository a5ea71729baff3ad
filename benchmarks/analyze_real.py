"""`companion analyze` on a real-like log: a 20,000-row, 30 Hz readings CSV without a mission
(analysis.synthetic: n = 4, 7 dB shadowing correlated over 30 m, 10 % lost, 30 % below
quality), the whole analysis (import, binning, channel fit, every strategy on the bins,
figures, exports, report) timed against a plain ``scipy.optimize.least_squares`` fit of the
same gated rows (east, north, A, n), with both estimates' errors.

    python benchmarks/analyze_real.py [--seed S] [--smoke]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
from scipy.optimize import least_squares

from companion.analysis.importers import import_log
from companion.analysis.pipeline import analyze_logs
from companion.analysis.synthetic import LOW_QUALITY, write_flight_csv


def plain_fit(path: Path) -> tuple[np.ndarray, float, float, float]:
    """least_squares on every gated reading: (east, north) metres, A (dB), n; and its time (s).
    Reading the rows (the importer) is not timed: both sides need it."""
    ms = import_log(path, None, None, min_quality=LOW_QUALITY).measurements
    t0 = time.perf_counter()
    a = np.array([[m.east_m, m.north_m, m.up_m] for m in ms])
    y = np.array([m.rssi_dbm for m in ms])

    def residual(p: np.ndarray) -> np.ndarray:
        d = np.linalg.norm(a - [p[0], p[1], 0.0], axis=1)
        return y - (p[2] - 10.0 * p[3] * np.log10(d))

    centre = (a[:, :2].min(axis=0) + a[:, :2].max(axis=0)) / 2
    p = least_squares(residual, [centre[0], centre[1], float(np.median(y)) + 60.0, 3.0]).x
    return p[:2], float(p[2]), float(p[3]), time.perf_counter() - t0


def main(seed: int, smoke: bool) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        csv = Path(tmp) / "flight.csv"
        flight = (write_flight_csv(csv, seed=seed, width_m=120.0, height_m=120.0) if smoke
                  else write_flight_csv(csv, seed=seed))
        truth = np.asarray(flight.target_enu_m[:2])
        t0 = time.perf_counter()
        result = analyze_logs([flight.path], Path(tmp) / "out",
                              lambda p: import_log(p, None, None, min_quality=LOW_QUALITY))
        analysis_s = time.perf_counter() - t0
        replay = result.analyses[0].replay
        position, a_db, n, plain_s = plain_fit(flight.path)
    fit = replay.channel_fit
    assert fit is not None
    primary = replay.primary
    print(f"{flight.rows} rows ({flight.low_quality} below quality, {flight.lost} lost), "
          f"{len(replay.range_m)} bins of {replay.bin_m:g} m")
    print(f"analysis (every strategy on the bins, figures, exports, report): {analysis_s:.2f} s")
    print(f"plain least_squares of the gated rows (east, north, A, n): {plain_s:.3f} s")
    print(f"ratio analysis / plain fit: {analysis_s / plain_s:.0f}x")
    print(f"errors (m): {primary.name} "
          f"{np.linalg.norm(primary.estimate_enu_m[-1, :2] - truth):.1f}, channel fit "
          f"{np.linalg.norm(fit.position_enu_m[:2] - truth):.1f}, plain fit "
          f"{np.linalg.norm(position - truth):.1f}")
    print(f"exponent (true {flight.exponent:g}): channel fit {fit.exponent:.2f}, plain fit "
          f"{n:.2f}; A (true {flight.a_db:g} dB): {fit.a_db:.1f}, plain {a_db:.1f}; sigma "
          f"{fit.sigma_db:.2f} dB (true {flight.sigma_db:g}), dc "
          f"{fit.decorrelation_m:.1f} m (true {flight.decorrelation_m:g})")
    if smoke:
        print("smoke run: a 120 x 120 m flight; its figures and errors mean nothing")


if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--smoke", action="store_true",
                    help="a small flight (checks the script runs; not the figures to quote)")
    args = ap.parse_args()
    main(args.seed, args.smoke)
