"""The self-contained HTML report: first each log's result (where the emitter is and how sure
we are, :func:`companion.result.result_text`), then each log's column (its map first, figures
inline as base64 PNG, damaged lines and events; several logs side by side), and last, behind a
fold, the summary table of every strategy x reference."""

from __future__ import annotations

import base64
import html
import math
from collections import Counter
from dataclasses import dataclass, fields
from pathlib import Path

from companion.analysis.replay import Replay
from companion.analysis.summary import SummaryRow
from companion.calibrate import PathLossFit
from companion.result import Result, result_text


@dataclass(frozen=True)
class LogAnalysis:
    """What ``companion analyze`` produced for one log: its replay, summary rows, path-loss fit,
    the files written (figures by stem, exports by kind) and the primary's result."""

    replay: Replay
    rows: list[SummaryRow]
    fit: PathLossFit | None
    figures: dict[str, Path]
    exports: dict[str, Path]
    result: Result


def _cell(value: object) -> str:
    if value is None:
        return "-"
    if isinstance(value, float):
        return f"{value:.2f}"
    return html.escape(str(value))


def summary_table(rows: list[SummaryRow]) -> str:
    """An HTML table of summary rows (primary rows in bold)."""
    names = [f.name for f in fields(SummaryRow)]
    head = "".join(f"<th>{html.escape(n)}</th>" for n in names)
    body = []
    for r in rows:
        cls = ' class="primary"' if r.primary else ""
        body.append(f"<tr{cls}>" + "".join(f"<td>{_cell(getattr(r, n))}</td>" for n in names)
                    + "</tr>")
    return f"<table><tr>{head}</tr>{''.join(body)}</table>"


def results_section(analyses: list[LogAnalysis]) -> str:
    """Each log's result block, as the console prints it, under the log's name."""
    blocks = "".join(f'<h3>{html.escape(a.replay.log.path.name)}</h3>'
                     f'<pre class="result">{html.escape(result_text(a.result))}</pre>'
                     for a in analyses)
    return f'<section id="result"><h2>Result</h2>{blocks}</section>'


def _image(path: Path) -> str:
    data = base64.b64encode(path.read_bytes()).decode("ascii")
    return f'<img alt="{html.escape(path.stem)}" src="data:image/png;base64,{data}">'


def _interval(ci: tuple[float, float] | None) -> str:
    return "" if ci is None else f"[{ci[0]:.2f}, {ci[1]:.2f}]"


def channel_text(replay: Replay) -> str | None:
    """The continuous log's readings, bins and fitted channel in one paragraph (None for a
    waypoint log)."""
    fit = replay.channel_fit
    if fit is None:
        return None
    imp, unit = replay.imported, replay.imported.get("rssi_unit", "dBm")
    gate = ""
    if imp.get("min_quality") is not None:
        gate = (f", {imp.get('below_quality', 0)} below quality {imp['min_quality']:g} "
                f"dropped")
    unplaced = (f", {imp['unplaced']} without a time or position skipped"
                if imp.get("unplaced") else "")
    ground = (f", {imp['on_ground']} on the ground before take-off or after landing dropped"
              if imp.get("on_ground") else "")
    rows = (f"{imp['rows']} rows ({imp.get('lost', 0)} lost{unplaced}{ground}{gate}); "
            if "rows" in imp else "")
    where = (f" (outside the area flown, towards {fit.direction})" if fit.outside else "")
    dc = ("too short a log for a decorrelation distance" if not math.isfinite(
        fit.decorrelation_m) else f"decorrelation distance {fit.decorrelation_m:.1f} m "
        f"(autocorrelation along the path fitted to {fit.correlated_share:.2f} exp(-lag/dc))")
    use = ("every strategy's ranges use this fit (a post-flight choice: the whole flight's "
           "fit converts the readings from the first bin on)" if replay.channel_fitted else
           "the ranges use the mission's path loss; this fit is a check")
    return (f"{rows}{fit.readings} readings in {fit.anchors} bins of {replay.bin_m:g} m of "
            f"travel. Channel fitted with the position (ML-CH: robust, A and n unknown): A "
            f"{fit.a_db:.2f} {unit} at 1 m, exponent n {fit.exponent:.2f}, sigma "
            f"{fit.sigma_db:.2f} dB per reading ({fit.anchor_sigma_db:.2f} dB per bin), {dc}; "
            f"emitter at east {fit.position_enu_m[0]:.1f} m, north "
            f"{fit.position_enu_m[1]:.1f} m{where}, predicted RMS error "
            f"{fit.predicted_error_m:.1f} m; {use}")


def _column(a: LogAnalysis) -> str:
    log = a.replay.log
    fit = ("no fit (too few readings)" if a.fit is None else
           f"over {a.fit.readings} readings, {100 * a.fit.confidence:g} % intervals: "
           f"PL0 {a.fit.pl0_db:.2f} dB at {a.fit.d0_m:g} m {_interval(a.fit.pl0_ci)}, "
           f"exponent {a.fit.exponent:.3f} {_interval(a.fit.exponent_ci)}, "
           f"sigma {a.fit.sigma_db:.2f} dB {_interval(a.fit.sigma_ci)}")
    damaged = (f"{log.damaged_lines} damaged lines skipped (line "
               f"{', '.join(map(str, log.damaged_line_numbers))})" if log.damaged_lines
               else "no damaged lines")
    events = Counter(e.name for e in log.events)
    event_text = ", ".join(f"{n} x{c}" for n, c in sorted(events.items())) or "none"
    primary = a.replay.primary.name
    channel = channel_text(a.replay)
    parts = [f"<h2>{html.escape(log.path.name)}</h2>",
             f"<p>{len(log.measurements)} measurements; primary {html.escape(primary)}; "
             f"{html.escape(damaged)}.</p>",
             *([] if channel is None else [f"<p>{html.escape(channel)}.</p>"]),
             f"<p>Fitted path loss: {html.escape(fit)}.</p>",
             f"<p>Events: {html.escape(event_text)}.</p>",
             *(_image(p) for p in a.figures.values())]
    return '<div class="log">' + "".join(parts) + "</div>"


STYLE = ("body{font-family:sans-serif;margin:1em}table{border-collapse:collapse;font-size:12px}"
         "td,th{border:1px solid #ccc;padding:2px 6px;text-align:right}"
         "tr.primary{font-weight:bold}pre.result{font-size:15px;background:#f4f4f4;padding:6px}"
         ".logs{display:flex;gap:1em;align-items:flex-start}"
         ".log{flex:1;min-width:0}img{max-width:100%;display:block;margin:0.5em 0}")


def render_report(analyses: list[LogAnalysis], comparison: Path | None = None,
                  title: str = "companion analyze") -> str:
    """The whole report as one HTML document (no external resources): the result first, then
    ``comparison`` (the figure of several logs together), each log's column (its map first),
    and the table of every strategy x reference behind a fold."""
    rows = [r for a in analyses for r in a.rows]
    return ("<!DOCTYPE html><html><head><meta charset=\"utf-8\">"
            f"<title>{html.escape(title)}</title><style>{STYLE}</style></head><body>"
            f"<h1>{html.escape(title)}</h1>"
            f"{results_section(analyses)}"
            f"{'' if comparison is None else _image(comparison)}"
            f'<div class="logs">{"".join(_column(a) for a in analyses)}</div>'
            f'<details id="strategies"><summary>Every strategy x reference ({len(rows)} rows)'
            "</summary>"
            "<p>Errors in metres: the distance to the true target where the log knows it, else "
            "the 95 % radius. radius_95_m: the radius of the circle about the estimate that "
            "holds the emitter with probability 0.95 (predicted_by: posterior, the likelihood "
            "of every reading; or fit, ML-CH's own covariance). dist: the flight distance after "
            "which the error stays below theta; gamma: the paper's reliability; no_fix: "
            "measurements from the third on without a fresh fix.</p>"
            f"{summary_table(rows)}</details>"
            "</body></html>")


def write_report(analyses: list[LogAnalysis], path: Path,
                 comparison: Path | None = None) -> Path:
    """Write :func:`render_report` to ``path``."""
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(render_report(analyses, comparison), encoding="utf-8")
    return path
