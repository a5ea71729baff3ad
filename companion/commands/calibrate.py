"""``companion calibrate``: fit PL0, the path-loss exponent and sigma (eq. 1) to readings at
known distances, and write the mission's ``radio:`` section."""

from __future__ import annotations

import argparse
import math
from pathlib import Path

from companion.errors import ConfigError

NAME = "calibrate"
HELP = "fit the path-loss model to readings at known distances (CSV or field log)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("data", help="CSV (distance_m, rssi_dbm or power_dbfs) or a field log "
                                     "(.jsonl) of a flight with a known target")
    parser.add_argument("--tx-power", type=float, required=True, dest="tx_power_dbm",
                        help="transmitter EIRP, dBm (required: the fit's PL0 or offset is "
                             "only as right as this)")
    parser.add_argument("--d0", type=float, default=1.0, dest="d0_m",
                        help="reference distance d0, metres (default 1)")
    parser.add_argument("--reference-pl0", type=float, dest="reference_pl0_db",
                        help="known PL0 at d0, dB: fit the dBFS->dBm offset instead of PL0")
    parser.add_argument("--free-space-at", type=float, dest="frequency_hz",
                        help="reference PL0 = free space at d0 at this frequency, Hz")
    parser.add_argument("--target", help="target position east,north,up (metres) for a log "
                                         "that does not know it")
    parser.add_argument("--confidence", type=float, default=0.95, help="interval level")
    parser.add_argument("--out", default="out/calibration/radio.yaml",
                        help="where to write the radio: section")


def _target(value: str | None) -> tuple[float, float, float] | None:
    if value is None:
        return None
    try:
        east, north, up = (float(v) for v in value.split(","))
    except ValueError:
        raise ConfigError("--target", "must be east,north,up in metres") from None
    return east, north, up


def run(args: argparse.Namespace) -> int:
    from companion.calibrate import fit_path_loss, read_csv, read_flight, write_radio_section
    from companion.channel import free_space_path_loss_db

    if not 0 < args.confidence < 1:
        raise ConfigError("--confidence", "must be between 0 and 1")
    reference = args.reference_pl0_db
    if args.frequency_hz is not None:
        reference = free_space_path_loss_db(args.d0_m, args.frequency_hz)
    readings = (read_flight(args.data, _target(args.target)) if Path(args.data).suffix ==
                ".jsonl" else read_csv(args.data, prefer_dbfs=reference is not None))
    if readings.in_dbfs and reference is None:
        raise ConfigError("--reference-pl0", "readings in dBFS need a reference PL0 "
                                             "(--reference-pl0 or --free-space-at)")
    fit = fit_path_loss(readings.distance_m, readings.rssi, tx_power_dbm=args.tx_power_dbm,
                        d0_m=args.d0_m, reference_pl0_db=reference, confidence=args.confidence,
                        gain_db=readings.gain_db if readings.in_dbfs else None)
    print(f"{readings.source}:")
    print(fit.report())
    if not math.isfinite(fit.exponent) or not 0 < fit.exponent <= 10:
        print("warning: the exponent is outside (0, 10]: check the distances")
    print(f"wrote {write_radio_section(fit, args.out)} (paste into the mission file)")
    return 0
