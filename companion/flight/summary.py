"""What a flight produced, and its end-of-flight console table."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from companion.flight.localizer import LiveEstimate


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
    """Per measurement: from the telemetry that signalled the arrival (continuous sampling: from
    the close of the bin) to the logged estimates."""
    readings: int = 0
    """Continuous sampling: readings logged (0 in the per-waypoint mode)."""
    dropped_callbacks: int = 0
    """MAVSDK's count of subscription callbacks it dropped (telemetry lost), at its last
    warning; each warning is a ``callbacks_dropped`` event."""

    @property
    def missed(self) -> int:
        """Waypoints logged ``waypoint_missed`` (off the track, or unread at the mission's
        end)."""
        return self.events.count("waypoint_missed")


def format_flight_summary(summary: FlightSummary) -> str:
    """Final estimate of every strategy x reference, primary first, and the threshold event."""
    lines = [f"field log: {summary.log_path}",
             (f"measurements: {summary.measurements} of {summary.waypoints} waypoints"
              if not summary.readings else f"measurements: {summary.measurements} bins of "
              f"{summary.readings} readings over {summary.waypoints} waypoints"),
             f"waypoints missed: {summary.missed}; MAVSDK dropped callbacks: "
             f"{summary.dropped_callbacks}",
             ("threshold reached at measurement "
              f"{summary.threshold_measurement + 1}" if summary.threshold_measurement is not None
              else "threshold not reached"),
             f"{'strategy':8} {'ref':4} {'east m':>8} {'north m':>8} {'state':>10}"]
    for est in summary.final:
        p = est.step.estimate_enu_m
        where = (f"{p[0]:8.1f} {p[1]:8.1f}" if np.isfinite(p).all() else f"{'-':>8} {'-':>8}")
        state = "fix" if est.step.fix.ok else ("held" if np.isfinite(p).all() else "no fix")
        mark = "*" if est.primary else " "
        lines.append(f"{est.strategy:8} {est.reference:4} {where} {state:>10} {mark}")
    return "\n".join(lines)
