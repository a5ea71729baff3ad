"""``companion analyze`` as a function: read logs, replay, score, draw, export, report.

Each log gets ``OUT/<log stem>/`` (figures and exports); ``OUT/report.html`` and
``OUT/summary.csv`` cover every log, and with several logs ``OUT/comparison.png`` draws their
primary errors together. A log that cannot be analysed (missing, no header,
unknown schema, no measurements) or that had damaged lines is recorded as a problem while the
others (and the valid part of a damaged log) are still analysed; the caller decides what a
problem means (the command exits non-zero with them).
"""

from __future__ import annotations

import csv
import logging
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path

from companion.analysis.exports import write_exports
from companion.analysis.figures import comparison_figure, path_loss_fit, write_figures
from companion.analysis.replay import Progress, no_progress, replay_log
from companion.analysis.report import LogAnalysis, write_report
from companion.analysis.summary import SummaryRow, replay_result, summarize
from companion.errors import CompanionError, FieldLogError
from companion.fieldlog import FieldLog, read_field_log

log = logging.getLogger(__name__)

LogReader = Callable[[Path], FieldLog]


@dataclass
class AnalyzeResult:
    """Every log analysed, the report, summary and (with several logs) comparison figure
    written, and one line per problem."""

    analyses: list[LogAnalysis] = field(default_factory=list)
    report: Path | None = None
    comparison: Path | None = None
    summary_csv: Path | None = None
    problems: list[str] = field(default_factory=list)

    @property
    def rows(self) -> list[SummaryRow]:
        """Summary rows of every log, in order."""
        return [r for a in self.analyses for r in a.rows]


def _unique_stem(path: Path, taken: set[str]) -> str:
    stem, k = path.stem, 2
    while stem in taken:
        stem, k = f"{path.stem}-{k}", k + 1
    taken.add(stem)
    return stem


def analyze_logs(paths: list[Path], out_dir: Path, reader: LogReader = read_field_log,
                 bin_m: float | None = None,
                 progress: Progress = no_progress) -> AnalyzeResult:
    """Analyse each log into ``out_dir``; ``reader`` turns a path into a FieldLog (the field
    log reader by default, or an importer). ``bin_m`` (metres) bins a continuous log's
    readings (default its mission's ``localization.bin_m``); ``progress`` wraps each replay's
    loop over the anchors."""
    result = AnalyzeResult()
    taken: set[str] = set()
    for path in paths:
        try:
            if path.is_file() and path.stat().st_size == 0:
                raise FieldLogError(f"{path}: the log is empty (0 bytes)")
            field_log = reader(path)
            if field_log.damaged_lines:
                lines = ", ".join(map(str, field_log.damaged_line_numbers))
                result.problems.append(f"{path}: {field_log.damaged_lines} damaged lines "
                                       f"skipped (line {lines})")
            replay = replay_log(field_log, bin_m, progress)
        except CompanionError as e:
            log.info("not analysed: %s", e)
            result.problems.append(str(e))
            continue
        log_dir = out_dir / _unique_stem(path, taken)
        found = replay_result(replay)
        result.analyses.append(LogAnalysis(replay, summarize(replay), path_loss_fit(replay),
                                           write_figures(replay, log_dir),
                                           write_exports(replay, log_dir, found), found))
    if len(result.analyses) > 1:
        result.comparison = out_dir / "comparison.png"
        comparison_figure([a.replay for a in result.analyses]).savefig(result.comparison,
                                                                       dpi=110)
    if result.analyses:
        result.report = write_report(result.analyses, out_dir / "report.html",
                                     result.comparison)
        result.summary_csv = out_dir / "summary.csv"
        with result.summary_csv.open("w", newline="", encoding="utf-8") as f:
            writer = csv.DictWriter(f, [fl.name for fl in fields(SummaryRow)])
            writer.writeheader()
            writer.writerows(asdict(r) for r in result.rows)
    return result
