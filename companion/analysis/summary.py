"""Score a replay with the paper's criteria (Section III-F) on the one flown trajectory.

The error curve of a strategy is its true error (metres, distance to the truth) where the truth
The error curve of a strategy is its true error (metres, distance to the truth) where the truth
is known, else its 95 % radius (``EstimatorTrack.radius95_m``: the error is below it with
probability 0.95; metres), never the CRLB, a floor; NaN before its first estimate. On that
curve: the required flight distance by the "drops below theta and stays below" rule, the
reliability gamma with gap beta, and the no-fix count from the third measurement on.
:func:`replay_result` is the primary's :class:`~companion.result.Result` after the last (or
any) measurement, judged on the same curve; the console table puts the paper's eight apart
from the estimators beyond the paper.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from companion.analysis.replay import EstimatorTrack, Replay
from companion.localization.metrics import FloatArray, reliability, required_flight_distance_m
from companion.localization.strategies import PAPER_STRATEGIES
from companion.result import Result, make_result


@dataclass(frozen=True, kw_only=True)
class SummaryRow:
    """One strategy x reference of one log. Distances and errors in metres; ``error_source`` is
    ``truth`` or ``predicted``; ``no_fix`` counts measurements from the third on without a fresh
    fix, out of ``scored``; ``radius_95_m`` the radius of the final estimate's 95 % circle
    (``predicted_by``: ``posterior`` or ``fit``, docs/localization.md)."""

    log: str
    strategy: str
    reference: str
    primary: bool
    error_source: str
    final_error_m: float | None
    predicted_error_m: float | None
    radius_95_m: float | None
    predicted_by: str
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
            radius_95_m=_finite(track.radius95_m[-1]), predicted_by=track.predicted_by[-1],
            required_flight_distance_m=required_flight_distance_m(
                curve, replay.flight_distance_m, loc.threshold_m),
            reliability=rel.gamma, rises=rel.rises,
            no_fix=int(np.sum(~track.fresh[2:])), scored=max(len(track.fresh) - 2, 0)))
    return rows


def replay_result(replay: Replay) -> Result:
    """The primary's result after the replay's last measurement (judged on the curve the
    criteria use: the true error where the log knows the truth, else the predicted error)."""
    track = replay.primary
    curve, source = error_curve(replay, track)
    truth = replay.truth_enu_m
    return make_result(
        estimator=track.name, estimate_enu_m=track.estimate_enu_m[-1],
        covariance_m2=track.covariance_m2[-1], radius_95_m=float(track.radius95_m[-1]),
        radius_source=track.predicted_by[-1],
        region=track.regions[-1], anchors=sum(1 for a in track.anchor_indices if a >= 0),
        error_m=curve, flight_distance_m=replay.flight_distance_m, error_source=source,
        threshold_m=replay.mission.localization.threshold_m, origin=replay.origin,
        true_error_m=None if truth is None else _finite(track.true_error_m[-1]),
        radius_curve_m=track.radius95_m)


def _num(value: float | None, fmt: str = "8.1f") -> str:
    return f"{'-':>8}" if value is None else format(value, fmt)


def format_summary(rows: list[SummaryRow]) -> str:
    """A fixed-width table of summary rows (``*`` marks the primary), for the console: the
    paper's eight strategies, then the estimators beyond the paper. ``r95_m`` is the final
    estimate's 95 % radius."""
    lines = [f"{'log':24} {'strategy':8} {'ref':4} {'final_m':>8} {'pred_m':>8} "
             f"{'r95_m':>9} {'dist_m':>8} {'gamma':>6} {'no_fix':>7}"]
    for title, group in (("the paper's strategies", [r for r in rows
                                                      if r.strategy in PAPER_STRATEGIES]),
                         ("estimators", [r for r in rows if r.strategy not in PAPER_STRATEGIES])):
        if group:
            lines.append(f"{title}:")
        for r in group:
            mark = "*" if r.primary else " "
            r95 = (f"{'-':>9}" if r.radius_95_m is None else
                   f"{r.radius_95_m:9.1f}")
            lines.append(f"{r.log[:24]:24} {r.strategy:8} {r.reference:3}{mark} "
                         f"{_num(r.final_error_m)} {_num(r.predicted_error_m)} "
                         f"{r95} "
                         f"{_num(r.required_flight_distance_m, '8.0f')} {r.reliability:6.2f} "
                         f"{r.no_fix:3d}/{r.scored:<3d}")
    return "\n".join(lines)
