"""``companion analyze``: replay, score, draw and export one or more flight logs.

Field logs (``.jsonl``) carry their mission; logs of other tools (a readings ``.csv``, a PX4
``.ulg``, an ArduPilot ``.tlog``/``.bin`` with ``--rssi``) are scored with ``--mission``.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable
from pathlib import Path

from companion.errors import ConfigError, FieldLogError
from companion.fieldlog import FieldLog, read_field_log

NAME = "analyze"
HELP = "replay every strategy over flight logs: summary table, figures, HTML report, exports"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("logs", nargs="+", type=Path,
                        help="field logs (.jsonl), or .csv/.ulg/.tlog/.bin with --mission")
    parser.add_argument("--out", type=Path, default=Path("out/analyze"),
                        help="output directory (default out/analyze)")
    parser.add_argument("--mission", type=Path,
                        help="mission YAML for logs that are not field logs (path loss, "
                             "strategy settings, origin)")
    parser.add_argument("--home", help="LAT,LON,ALT of the ENU origin for imported logs when "
                                       "the mission's origin is the vehicle's home")
    parser.add_argument("--rssi", type=Path,
                        help="CSV of time, rssi_dbm to join with a .ulg/.tlog/.bin by time")


def _reader(args: argparse.Namespace) -> Callable[[Path], FieldLog]:
    """Path -> FieldLog: the field log reader for .jsonl, an importer (with the mission and
    origin, checked here once) for the rest."""
    if all(p.suffix.lower() == ".jsonl" for p in args.logs):
        return read_field_log
    from companion.analysis.importers import import_log
    from companion.commands._common import mission_home
    from companion.config import load_mission
    from companion.flight.waypoints import resolve_origin

    if args.mission is None:
        raise ConfigError("--mission", "logs that are not field logs (.jsonl) need the "
                                       "mission file they were flown with")
    mission = load_mission(args.mission)
    origin = resolve_origin(mission, mission_home(mission, args.home))

    def read(path: Path) -> FieldLog:
        if path.suffix.lower() == ".jsonl":
            return read_field_log(path)
        return import_log(path, mission, origin, args.rssi)
    return read


def run(args: argparse.Namespace) -> int:
    from companion.analysis import format_summary
    from companion.analysis.pipeline import analyze_logs

    result = analyze_logs(list(args.logs), args.out, _reader(args))
    if result.analyses:
        print(format_summary(result.rows))
        for a in result.analyses:
            fit = a.fit
            if fit is not None:
                print(f"{a.replay.log.path.name}: path loss fit PL0 {fit.pl0_db:.2f} dB, "
                      f"exponent {fit.exponent:.3f}, sigma {fit.sigma_db:.2f} dB "
                      f"({fit.readings} readings)")
        print(f"wrote {result.report}, {result.summary_csv} and "
              f"{', '.join(str(a.figures['map'].parent) for a in result.analyses)}/")
    if result.problems:
        raise FieldLogError("; ".join(result.problems))
    return 0
