"""``companion analyze``: replay, score, draw and export one or more field logs."""

from __future__ import annotations

import argparse
from pathlib import Path

from companion.errors import FieldLogError

NAME = "analyze"
HELP = "replay every strategy over field logs: summary table, figures, HTML report, exports"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("logs", nargs="+", type=Path, help="field logs (.jsonl) of flights")
    parser.add_argument("--out", type=Path, default=Path("out/analyze"),
                        help="output directory (default out/analyze)")


def run(args: argparse.Namespace) -> int:
    from companion.analysis import format_summary
    from companion.analysis.pipeline import analyze_logs

    result = analyze_logs(list(args.logs), args.out)
    if result.analyses:
        print(format_summary(result.rows))
        for a in result.analyses:
            fit = a.fit
            if fit is not None:
                print(f"{a.replay.log.path.name}: path loss fit PL0 {fit.pl0_db:.2f} dB, "
                      f"exponent {fit.exponent:.3f}, sigma {fit.sigma_db:.2f} dB "
                      f"({fit.count} readings)")
        print(f"wrote {result.report}, {result.summary_csv} and "
              f"{', '.join(str(a.figures['map'].parent) for a in result.analyses)}/")
    if result.problems:
        raise FieldLogError("; ".join(result.problems))
    return 0
