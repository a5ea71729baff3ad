"""``companion radio measure``: one measurement from a radio driver, as JSON, for bench checks;
with ``--distance-m D --append BENCH.csv`` also a row of the bench calibration file that
``companion calibrate`` fits (docs/radios.md, "Calibrating at the bench")."""

from __future__ import annotations

import argparse
import asyncio
import csv
import json
import math
import time
from pathlib import Path
from typing import Any

from companion.errors import ConfigError

NAME = "radio"
HELP = "bench tools for a radio driver (radio measure DRIVER: one reading as JSON)"
BENCH_COLUMNS = ("time_utc", "distance_m", "driver", "gain_db", "power_dbfs", "rssi_dbm",
                 "samples", "clipped")
"""The bench calibration file's columns (one row per reading)."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="action", required=True)
    measure = sub.add_parser("measure", help="take one reading and print it as JSON")
    measure.add_argument("driver", help="driver name (companion radios lists them)")
    measure.add_argument("-o", "--option", action="append", default=[], metavar="KEY=VALUE",
                         help="a radio.options entry (YAML value), e.g. -o center_hz=433.92e6")
    measure.add_argument("--mission", help="mission YAML: its radio.options (when it names "
                                           "the same driver) and channel model")
    measure.add_argument("--samples", type=int, default=1, help="samples per reading")
    measure.add_argument("--dwell", type=float, default=0.0, help="dwell, seconds")
    measure.add_argument("--distance-m", type=float,
                         help="the transmitter's distance (metres) for --append")
    measure.add_argument("--append", type=Path, metavar="BENCH.csv",
                         help="append the reading to this bench calibration file (created "
                              "with its header; needs --distance-m)")


def parse_options(pairs: list[str]) -> dict[str, Any]:
    """``KEY=VALUE`` pairs to an options dict: numbers as numbers (``1e5`` too, which YAML 1.1
    reads as a string), anything else as YAML ('auto', a path, ``{20: -60}``)."""
    options: dict[str, Any] = {}
    for pair in pairs:
        key, sep, value = pair.partition("=")
        if not sep or not key:
            raise ConfigError("--option", f"{pair!r} is not KEY=VALUE")
        options[key.strip()] = _value(value)
    return options


def _value(text: str) -> Any:
    import yaml

    for number in (int, float):
        try:
            return number(text)
        except ValueError:
            pass
    return yaml.safe_load(text)


def _finite(value: float) -> float | None:
    return value if math.isfinite(value) else None


async def measure(driver: str, options: dict[str, Any], mission_path: str | None,
                  samples: int, dwell_s: float) -> dict[str, Any]:
    """One reading from ``driver`` as a JSON-ready dict (dBFS, dBm, IQ samples, clipping)."""
    from companion.config import Radio, load_mission
    from companion.radio import make_driver
    from companion.radio.driver import RadioContext

    mission = load_mission(mission_path) if mission_path else None
    radio_cfg = mission.radio if mission is not None else Radio()
    if mission is not None and mission.radio.driver == driver:
        options = {**mission.radio.options, **options}
    context = RadioContext(channel=radio_cfg.channel(),
                           target_enu_m=radio_cfg.simulated_target_enu_m, seed=0,
                           world=radio_cfg.world())
    radio: Any = make_driver(driver, options, context)
    try:
        position = (0.0, 0.0, 0.0)
        if hasattr(radio, "capture"):
            capture = await radio.capture(position, samples, dwell_s)
            result = {"driver": driver, **capture.power.as_dict(),
                      "center_hz": capture.center_hz, "sample_rate_hz": capture.sample_rate_hz,
                      "gain_db": capture.gain_db, "samples": samples,
                      "quality": capture.reading.quality}
        else:
            reading = await radio.read(position, samples, dwell_s)
            result = {"driver": driver, "power_dbfs": None, "rssi_dbm": reading.rssi_dbm,
                      "samples": reading.samples, "clipped": reading.saturated,
                      "quality": reading.quality}
    finally:
        await radio.close()
    return {k: _finite(v) if isinstance(v, float) else v for k, v in result.items()}


def append_bench_row(path: Path, distance_m: float, result: dict[str, Any]) -> int:
    """Append ``result`` (a :func:`measure` dict) as a row of the bench file ``path``; the
    number of rows it then has. A file with other columns is refused."""
    row = {"time_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
           "distance_m": distance_m, **{k: result.get(k) for k in BENCH_COLUMNS[2:]}}
    exists = path.is_file() and path.stat().st_size > 0
    if exists:
        with path.open(newline="", encoding="utf-8") as f:
            header = next(csv.reader(f), [])
            rows = sum(1 for _ in f)
        if tuple(header) != BENCH_COLUMNS:
            raise ConfigError("--append", f"{path} has other columns ({', '.join(header)}); "
                                          f"give a new file")
    else:
        path.parent.mkdir(parents=True, exist_ok=True)
        rows = 0
    with path.open("a", newline="", encoding="utf-8") as f:
        writer = csv.DictWriter(f, fieldnames=BENCH_COLUMNS)
        if not exists:
            writer.writeheader()
        writer.writerow({k: "" if v is None else v for k, v in row.items()})
    return rows + 1


def run(args: argparse.Namespace) -> int:
    if args.samples < 1:
        raise ConfigError("--samples", "must be >= 1")
    if (args.append is None) != (args.distance_m is None):
        raise ConfigError("--append" if args.append is None else "--distance-m",
                          "a bench row needs both --distance-m D and --append BENCH.csv")
    if args.distance_m is not None and not args.distance_m > 0:
        raise ConfigError("--distance-m", f"must be > 0 metres, got {args.distance_m:g}")
    result = asyncio.run(measure(args.driver, parse_options(args.option), args.mission,
                                 args.samples, args.dwell))
    print(json.dumps(result))
    if args.append is None:
        return 0
    if result.get("clipped"):
        print(f"not appended to {args.append}: the reading clipped (a lower bound of the "
              f"power); lower the gain (-o gain_db=...) or move the transmitter away")
        return 1
    rows = append_bench_row(args.append, args.distance_m, result)
    print(f"appended to {args.append} ({rows} readings)")
    return 0
