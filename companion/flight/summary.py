"""What a flight produced, the primary's result after each measurement, and the end-of-flight
console block: the per-strategy table (the paper's eight apart from the estimators) and the
result last."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from companion.flight.localizer import LiveEstimate
from companion.flight.records import TruthEnu, threshold_error_m, true_error_m
from companion.geo import GeoOrigin
from companion.localization.strategies import PAPER_STRATEGIES
from companion.result import Result, make_result, result_text


@dataclass
class FlightSummary:
    """What a flight produced."""

    log_path: Path
    measurements: int = 0
    waypoints: int = 0
    threshold_measurement: int | None = None
    final: list[LiveEstimate] = field(default_factory=list)
    events: list[str] = field(default_factory=list)
    latencies_s: list[float] = field(default_factory=list)
    """Per measurement, wall seconds from the arrival of the position it was taken at
    (continuous sampling: from the close of the bin) to the measurement in the field log."""
    estimate_lags_s: list[float] = field(default_factory=list)
    """Per measurement, wall seconds from the measurement in the field log to every
    strategy's estimate of it there (the estimators run behind the measurements)."""
    readings: int = 0
    """Continuous sampling: readings logged (0 in the per-waypoint mode)."""
    skipped_waypoints: int = 0
    """Active search: lawnmower waypoints it meant not to fly (of ``waypoints``)."""
    result: Result | None = None
    """The primary's result after the newest measurement (None before the first)."""
    dropped_callbacks: int = 0
    """MAVSDK's count of subscription callbacks it dropped (telemetry lost), at its last
    warning; each warning is a ``callbacks_dropped`` event."""

    @property
    def missed(self) -> int:
        """Waypoints logged ``waypoint_missed`` (off the track, or unread at the mission's
        end)."""
        return self.events.count("waypoint_missed")


class ResultFollower:
    """The primary estimator's :class:`~companion.result.Result` after every measurement of a
    live flight: keeps the error judged against theta (the threshold event's, metres) and the
    flight distance (metres) per measurement, and the anchor count of the newest fix."""

    def __init__(self, origin: GeoOrigin, threshold_m: float, truth_enu_m: TruthEnu) -> None:
        self._origin, self._threshold_m, self._truth = origin, threshold_m, truth_enu_m
        self._errors: list[float] = []
        self._radii: list[float] = []
        self._flown: list[float] = []
        self._anchors = 0

    def add(self, primary: LiveEstimate, flight_distance_m: float) -> Result:
        """The result after the measurement the primary estimate ``primary`` took in."""
        error, source = threshold_error_m(primary, self._truth)
        self._errors.append(math.nan if error is None else error)
        self._radii.append(math.nan if primary.radius95_m is None else primary.radius95_m)
        self._flown.append(flight_distance_m)
        if bool(primary.step.fix.ok):
            sel = primary.step.selection
            self._anchors = (primary.readings if sel is None or sel.indices is None
                             else int(np.sum(np.asarray(sel.indices) >= 0)))
        return make_result(
            estimator=f"{primary.strategy}/{primary.reference}",
            estimate_enu_m=primary.step.estimate_enu_m, covariance_m2=primary.covariance_m2,
            radius_95_m=primary.radius95_m, radius_source=primary.predicted_by,
            region=primary.region_call,
            anchors=self._anchors, error_m=self._errors, flight_distance_m=self._flown,
            error_source=source, threshold_m=self._threshold_m, origin=self._origin,
            true_error_m=true_error_m(primary, self._truth), radius_curve_m=self._radii)


def _table(estimates: list[LiveEstimate]) -> list[str]:
    """The final estimate of every strategy x reference: the paper's eight, then the
    estimators beyond the paper (``*`` marks the primary)."""
    lines = []
    for title, group in (("the paper's strategies", [e for e in estimates
                                                      if e.strategy in PAPER_STRATEGIES]),
                         ("estimators", [e for e in estimates
                                         if e.strategy not in PAPER_STRATEGIES])):
        if not group:
            continue
        lines.append(f"{title + ':':24} {'east m':>8} {'north m':>8} {'state':>10}")
        for est in group:
            p = est.step.estimate_enu_m
            where = (f"{p[0]:8.1f} {p[1]:8.1f}" if np.isfinite(p).all()
                     else f"{'-':>8} {'-':>8}")
            state = ("no fix" if not np.isfinite(p).all() else
                     "implausible" if est.region == "implausible" else
                     "fix" if est.step.fix.ok else "held")
            mark = "*" if est.primary else " "
            lines.append(f"  {est.strategy:8} {est.reference:4}{'':9} {where} {state:>10} "
                         f"{mark}".rstrip())
    return lines


def _measurements_line(summary: FlightSummary) -> str:
    meant = summary.waypoints - summary.skipped_waypoints
    skipped = (f" ({summary.skipped_waypoints} lawnmower waypoints skipped by the active "
               f"search)" if summary.skipped_waypoints else "")
    return (f"measurements: {summary.measurements} of {meant} waypoints{skipped}"
            if not summary.readings else f"measurements: {summary.measurements} bins of "
            f"{summary.readings} readings over {meant} waypoints{skipped}")


def _threshold_line(summary: FlightSummary) -> str:
    return ("threshold reached at measurement "
            f"{summary.threshold_measurement + 1}" if summary.threshold_measurement is not None
            else "threshold not reached")


def format_flight_summary(summary: FlightSummary) -> str:
    """The flight's counts, the threshold event, every strategy x reference's final estimate
    and, last, the primary's result block (:func:`companion.result.result_text`)."""
    lines = [f"field log: {summary.log_path}", _measurements_line(summary),
             f"waypoints missed: {summary.missed}; MAVSDK dropped callbacks: "
             f"{summary.dropped_callbacks}",
             _threshold_line(summary), *_table(summary.final)]
    if summary.result is not None:
        lines.append(result_text(summary.result))
    return "\n".join(lines)


def format_interrupted_summary(summary: FlightSummary | None) -> str:
    """What an interrupted flight got, in the end block's words: the field log (valid up to
    its last record), the measurements so far, the threshold and the primary's last result;
    ``summary`` None: stopped before the field log was opened."""
    if summary is None:
        return "field log: none (stopped before the vehicle was ready)"
    lines = [f"field log: {summary.log_path}", _measurements_line(summary),
             _threshold_line(summary)]
    if summary.result is not None:
        lines.append(result_text(summary.result))
    return "\n".join(lines)
