"""``companion analyze``: replay, score, draw and export one or more flight logs.

Field logs (``.jsonl``) carry their mission. A readings ``.csv`` needs none: without
``--mission`` its frame, area and altitude datum come from the track and the channel is fitted
(docs/analysis.md). Autopilot logs (``.ulg``, ``.tlog``/``.bin`` with ``--rssi``) need
``--mission``, which, when given, overrides what a CSV's track implies.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import TYPE_CHECKING

from companion.errors import ConfigError, FieldLogError

if TYPE_CHECKING:
    from companion.fieldlog import FieldLog

NAME = "analyze"
HELP = "replay every strategy over flight logs: summary table, figures, HTML report, exports"
AUTOPILOT_SUFFIXES = (".ulg", ".tlog", ".bin")


def _positive(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected metres, got {text!r}") from None
    if not value > 0:
        raise argparse.ArgumentTypeError(f"must be > 0, got {text!r}")
    return value


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("logs", nargs="+", type=Path,
                        help="field logs (.jsonl), readings .csv, or .ulg/.tlog/.bin with "
                             "--rssi and --mission")
    parser.add_argument("--out", type=Path, default=Path("out/analyze"),
                        help="output directory (default out/analyze)")
    parser.add_argument("--mission", type=Path,
                        help="mission YAML for logs that are not field logs (path loss, "
                             "strategy settings, origin); a CSV without it is analysed in "
                             "the frame of its own track with the channel fitted")
    parser.add_argument("--home", help="LAT,LON,ALT of the ENU origin for imported logs when "
                                       "the mission's origin is the vehicle's home")
    parser.add_argument("--rssi", type=Path,
                        help="CSV of time, rssi_dbm to join with a .ulg/.tlog/.bin by time")
    parser.add_argument("--min-quality", type=float, metavar="Q",
                        help="drop imported readings whose quality column is below Q "
                             "(default the mission's radio.min_quality: none)")
    parser.add_argument("--bin-m", type=_positive, metavar="M",
                        help="bin an imported log's readings per M metres of travel "
                             "(default localization.bin_m, 10 m)")
    parser.add_argument("-q", "--quiet", action="store_true", help="no progress bar")


def _reader(args: argparse.Namespace) -> Callable[[Path], FieldLog]:
    """Path -> FieldLog: the field log reader for .jsonl, an importer (with the mission and
    origin, checked here once) for the rest."""
    from companion.fieldlog import read_field_log

    if all(p.suffix.lower() == ".jsonl" for p in args.logs):
        return read_field_log
    from companion.analysis.importers import import_log

    if args.mission is None:
        if any(p.suffix.lower() in AUTOPILOT_SUFFIXES for p in args.logs):
            raise ConfigError("--mission", "autopilot logs (.ulg, .tlog, .bin) need the "
                                           "mission file they were flown with")

        def read_alone(path: Path) -> FieldLog:
            if path.suffix.lower() == ".jsonl":
                return read_field_log(path)
            return import_log(path, None, None, args.rssi, args.min_quality)
        return read_alone

    from companion.commands._common import mission_home
    from companion.config import load_mission
    from companion.flight.waypoints import resolve_origin

    mission = load_mission(args.mission)
    origin = resolve_origin(mission, mission_home(mission, args.home))

    def read(path: Path) -> FieldLog:
        if path.suffix.lower() == ".jsonl":
            return read_field_log(path)
        return import_log(path, mission, origin, args.rssi, args.min_quality)
    return read


def _progress(quiet: bool) -> Callable[[Iterable[int], int], Iterable[int]]:
    """A tqdm bar over a replay's anchors on a terminal (none with --quiet or off a TTY)."""
    from tqdm import tqdm

    def bar(items: Iterable[int], total: int) -> Iterable[int]:
        return tqdm(items, total=total, desc="replay", unit="anchor", leave=False,
                    disable=True if quiet else None)
    return bar


def run(args: argparse.Namespace) -> int:
    from companion.analysis import format_summary
    from companion.analysis.pipeline import analyze_logs
    from companion.analysis.report import channel_text
    from companion.result import result_text

    result = analyze_logs(list(args.logs), args.out, _reader(args), args.bin_m,
                          _progress(args.quiet))
    if result.analyses:
        print(format_summary(result.rows))
        for a in result.analyses:
            name = a.replay.log.path.name
            read_as = a.replay.log.header.get("import", {}).get("read_as")
            if read_as:
                print(f"{name}: read {read_as}")
            channel = channel_text(a.replay)
            if channel is not None:
                print(f"{name}: {channel}")
            fit = a.fit
            if fit is not None:
                print(f"{name}: path loss fit PL0 {fit.pl0_db:.2f} dB, "
                      f"exponent {fit.exponent:.3f}, sigma {fit.sigma_db:.2f} dB "
                      f"({fit.readings} readings)")
        print(f"wrote {result.report}, {result.summary_csv} and "
              f"{', '.join(str(a.figures['map'].parent) for a in result.analyses)}/")
        for a in result.analyses:  # last: the result of each log
            if len(result.analyses) > 1:
                print(f"{a.replay.log.path.name}:")
            print(result_text(a.result))
    if result.problems:
        raise FieldLogError("; ".join(result.problems))
    return 0
