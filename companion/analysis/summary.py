"""Score a replay with the paper's criteria (Section III-F) on the one flown trajectory.

The error curve of a strategy is its true error (metres, distance to the truth) where the truth
is known, else its 95 % radius (``EstimatorTrack.radius95_m``: the error is below it with
probability 0.95; metres), never the CRLB, a floor; NaN before its first estimate. On that
curve: the required flight distance by the "drops below theta and stays below" rule, the
reliability gamma with gap beta, and the no-fix count from the third measurement on.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from companion.analysis.replay import EstimatorTrack, Replay
from companion.localization.metrics import FloatArray, reliability, required_flight_distance_m


@dataclass(frozen=True, kw_only=True)
class SummaryRow:
    """One strategy x reference of one log. Distances and errors in metres; ``error_source`` is
    ``truth`` or ``predicted``; ``no_fix`` counts measurements from the third on without a fresh
    fix, out of ``scored``."""

    log: str
    strategy: str
    reference: str
    primary: bool
    error_source: str
    final_error_m: float | None
    predicted_error_m: float | None
    required_flight_distance_m: float | None
    reliability: float
    rises: int
    no_fix: int
    scored: int


def error_curve(replay: Replay, track: EstimatorTrack) -> tuple[FloatArray, str]:
    """The curve the criteria are computed on (metres, NaN = no estimate) and its source."""
    if replay.truth_enu_m is not None:
        return track.true_error_m, "truth"
    return track.radius95_m, "predicted"


def _finite(value: float) -> float | None:
    return float(value) if math.isfinite(value) else None


def summarize(replay: Replay, name: str | None = None) -> list[SummaryRow]:
    """One row per strategy x reference (primary first)."""
    loc = replay.mission.localization
    rows = []
    for track in replay.tracks:
        curve, source = error_curve(replay, track)
        rel = reliability(curve, loc.reliability_beta_m)
        rows.append(SummaryRow(
            log=name or replay.log.path.name, strategy=track.strategy,
            reference=track.reference, primary=track.primary, error_source=source,
            final_error_m=_finite(track.true_error_m[-1]),
            predicted_error_m=_finite(track.predicted_error_m[-1]),
            required_flight_distance_m=required_flight_distance_m(
                curve, replay.flight_distance_m, loc.threshold_m),
            reliability=rel.gamma, rises=rel.rises,
            no_fix=int(np.sum(~track.fresh[2:])), scored=max(len(track.fresh) - 2, 0)))
    return rows


def _num(value: float | None, fmt: str = "8.1f") -> str:
    return f"{'-':>8}" if value is None else format(value, fmt)


def format_summary(rows: list[SummaryRow]) -> str:
    """A fixed-width table of summary rows (``*`` marks the primary), for the console."""
    lines = [f"{'log':24} {'strategy':8} {'ref':4} {'final_m':>8} {'pred_m':>8} "
             f"{'dist_m':>8} {'gamma':>6} {'no_fix':>7}"]
    for r in rows:
        mark = "*" if r.primary else " "
        lines.append(f"{r.log[:24]:24} {r.strategy:8} {r.reference:3}{mark} "
                     f"{_num(r.final_error_m)} {_num(r.predicted_error_m)} "
                     f"{_num(r.required_flight_distance_m, '8.0f')} {r.reliability:6.2f} "
                     f"{r.no_fix:3d}/{r.scored:<3d}")
    return "\n".join(lines)
