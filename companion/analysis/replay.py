"""Replay a field log: every strategy x reference over its measurements, as the live loop did.

The live loop (``companion.flight.runner``) feeds :class:`~companion.flight.localizer.LiveLocalizer`
one anchor per measurement, the ENU position (metres) and the range of eq. (1) inverted (metres).
The replay feeds it the logged measurements in order, with the mission of the log's header, so a
replay of an intact log reproduces the logged estimates.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from companion.config import Mission, parse_mission
from companion.errors import FieldLogError
from companion.fieldlog import FieldLog
from companion.flight.localizer import LiveLocalizer
from companion.geo import GeoOrigin
from companion.localization import REFERENCES, STRATEGIES, Reference

log = logging.getLogger(__name__)

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class EstimatorTrack:
    """One strategy x reference over the flight, one row per measurement.

    ``estimate_enu_m`` (M, 3) is the reported estimate (NaN before the first fix); ``fresh`` (M,)
    marks a fix of the newest anchor set; ``predicted_error_m`` (M,) the CRLB of the last fix's
    anchors (NaN where none); ``true_error_m`` (M,) the horizontal-and-vertical distance to the
    truth (NaN without truth or estimate); ``anchor_indices`` the anchors of the last fresh fix.
    """

    strategy: str
    reference: Reference
    primary: bool
    estimate_enu_m: FloatArray
    fresh: npt.NDArray[np.bool_]
    predicted_error_m: FloatArray
    true_error_m: FloatArray
    anchor_indices: tuple[int, ...]

    @property
    def name(self) -> str:
        """``STRATEGY/REFERENCE``, e.g. ``CUM/DRL``."""
        return f"{self.strategy}/{self.reference}"


@dataclass(frozen=True)
class Replay:
    """A log replayed: its mission, ENU origin, the anchors (M, 3) in ENU metres, RSSI (dBm),
    ranges (metres), flight distances (metres), the truth (ENU metres, None when the radio did not
    know it) and one track per strategy x reference (primary first)."""

    log: FieldLog
    mission: Mission
    origin: GeoOrigin
    anchors_enu_m: FloatArray
    rssi_dbm: FloatArray
    range_m: FloatArray
    flight_distance_m: FloatArray
    truth_enu_m: FloatArray | None
    tracks: tuple[EstimatorTrack, ...]

    @property
    def primary(self) -> EstimatorTrack:
        """The track of the flight's primary strategy x reference."""
        return next(t for t in self.tracks if t.primary)


def log_mission(field_log: FieldLog) -> Mission:
    """The mission recorded in a log's header (validated again)."""
    data = field_log.header.get("mission")
    if data is None:
        raise FieldLogError(f"{field_log.path}: the header has no mission")
    return parse_mission(data, f"{field_log.path}: header.mission")


def log_origin(field_log: FieldLog, mission: Mission) -> GeoOrigin:
    """The ENU origin of the log: the header's, else the mission's point."""
    o = field_log.header.get("origin") or {}
    lat, lon = o.get("lat_deg", mission.origin.lat_deg), o.get("lon_deg", mission.origin.lon_deg)
    if lat is None or lon is None:
        raise FieldLogError(f"{field_log.path}: the header has no origin")
    return GeoOrigin(lat_deg=float(lat), lon_deg=float(lon),
                     alt_m=float(o.get("alt_m", mission.origin.alt_m)))


def log_truth(field_log: FieldLog, mission: Mission) -> FloatArray | None:
    """The simulated target (ENU metres) when the log's ranges carry a truth, else None."""
    if any(m.true_range_m is not None for m in field_log.measurements):
        return np.asarray(mission.radio.simulated_target_enu_m, dtype=float)
    return None


def replay_log(field_log: FieldLog) -> Replay:
    """Re-run every registered strategy x reference over the log's measurements.

    Raises FieldLogError when the log has no measurement.
    """
    if not field_log.measurements:
        raise FieldLogError(f"{field_log.path}: no measurements to analyse "
                            f"({field_log.damaged_lines} damaged lines)")
    mission = log_mission(field_log)
    loc, channel = mission.localization, mission.radio.channel()
    primary_cfg = field_log.header.get("primary") or {}
    reference: Reference = ("SRL" if primary_cfg.get("reference", loc.reference) == "SRL"
                            else "DRL")
    primary = (str(primary_cfg.get("strategy", loc.strategy)), reference)
    localizer = LiveLocalizer(tuple(STRATEGIES), REFERENCES, primary,
                              loc.solver(mission.survey), loc.target_up_m, channel.exponent,
                              channel.shadowing_sigma_db)
    ms = field_log.measurements
    anchors = np.array([[m.east_m, m.north_m, m.up_m] for m in ms], dtype=float)
    truth = log_truth(field_log, mission)
    n = len(ms)
    est: dict[tuple[str, Reference], FloatArray] = {}
    fresh: dict[tuple[str, Reference], npt.NDArray[np.bool_]] = {}
    predicted: dict[tuple[str, Reference], FloatArray] = {}
    anchors_used: dict[tuple[str, Reference], tuple[int, ...]] = {}
    is_primary: dict[tuple[str, Reference], bool] = {}
    for i, m in enumerate(ms):
        for e in localizer.add((m.east_m, m.north_m, m.up_m), m.range_m):
            key = (e.strategy, e.reference)
            if key not in est:
                est[key] = np.full((n, 3), np.nan)
                fresh[key] = np.zeros(n, dtype=bool)
                predicted[key] = np.full(n, np.nan)
                is_primary[key] = e.primary
            est[key][i] = e.step.estimate_enu_m
            fresh[key][i] = bool(e.step.fix.ok)
            if e.predicted_error_m is not None:
                predicted[key][i] = e.predicted_error_m
            if bool(e.step.fix.ok):
                sel = e.step.selection
                anchors_used[key] = (tuple(range(i + 1)) if sel is None or sel.indices is None
                                     else tuple(int(k) for k in np.asarray(sel.indices).ravel()))
    tracks = []
    for key, positions in est.items():
        error = (np.linalg.norm(positions - truth, axis=1) if truth is not None
                 else np.full(n, np.nan))
        tracks.append(EstimatorTrack(key[0], key[1], is_primary[key],
                                     positions, fresh[key], predicted[key], error,
                                     anchors_used.get(key, ())))
    tracks.sort(key=lambda t: not t.primary)
    _check_against_log(field_log, tracks)
    return Replay(field_log, mission, log_origin(field_log, mission), anchors,
                  np.array([m.rssi_dbm for m in ms], dtype=float),
                  np.array([m.range_m for m in ms], dtype=float),
                  np.array([m.flight_distance_m for m in ms], dtype=float), truth, tuple(tracks))


def _check_against_log(field_log: FieldLog, tracks: list[EstimatorTrack]) -> None:
    """Log a warning where a logged estimate differs from the replay by more than 1 mm (not
    checked after damaged lines: a lost measurement shifts the logged indices)."""
    if field_log.damaged_lines:
        return
    by_key: dict[tuple[str, str], EstimatorTrack] = {(t.strategy, t.reference): t for t in tracks}
    worst = 0.0
    for e in field_log.estimates:
        track = by_key.get((e.strategy, e.reference))
        if track is None or e.east_m is None or e.north_m is None:
            continue
        if e.measurement_index >= len(track.estimate_enu_m):
            continue
        replayed = track.estimate_enu_m[e.measurement_index]
        worst = max(worst, float(np.hypot(replayed[0] - e.east_m, replayed[1] - e.north_m)))
    if worst > 1e-3:
        log.warning("%s: replayed estimates differ from the logged ones by up to %.3f m",
                    field_log.path, worst)
