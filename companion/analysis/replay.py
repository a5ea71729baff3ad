"""Replay a field log: every strategy x reference over its measurements, as the live loop did.

The live loop (``companion.flight.runner``) feeds :class:`~companion.flight.localizer.LiveLocalizer`
one anchor per measurement, the ENU position (metres) and the range of eq. (1) inverted (metres).
The replay feeds it the logged measurements in order, with the mission of the log's header, so a
replay of an intact log reproduces the logged estimates.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Iterable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from companion.analysis.channel_fit import ChannelFit, fit_channel
from companion.config import Mission, parse_mission, with_overrides
from companion.errors import FieldLogError
from companion.fieldlog import FieldLog
from companion.flight.localizer import LiveLocalizer
from companion.geo import GeoOrigin
from companion.localization import REFERENCES, STRATEGIES, Reference
from companion.localization.area import AreaBox
from companion.localization.binning import bin_by_travel, travel_m
from companion.localization.plausible_region import RegionCall

log = logging.getLogger(__name__)

FloatArray = npt.NDArray[np.float64]

POSTERIOR_THREADS = 2
"""Threads a replay runs the error models' posteriors on, side by side (post-flight, the
machine is the analyst's; a flight's estimator runs them one after the other)."""


@dataclass(frozen=True)
class EstimatorTrack:
    """One strategy x reference over the flight, one row per measurement.

    ``estimate_enu_m`` (M, 3) is the reported estimate (NaN before the first fix); ``fresh`` (M,)
    marks a fix of the newest anchor set; ``predicted_error_m`` (M,) the predicted RMS error of
    the estimate (the flight's :class:`~companion.flight.localizer.LiveEstimate`: the posterior,
    or ML-CH's own covariance; NaN where none), ``covariance_m2`` (M, 2, 2) the (east, north)
    covariance behind it (m^2, NaN where none), ``radius95_m`` (M,) its 95 % radius,
    ``crlb_m`` (M,) the CRLB of the last fix's anchors (a floor), ``predicted_by`` (M,) where
    the prediction comes from (``posterior`` or ``fit``), ``outside`` (M,) the compass point
    where the estimator found the emitter outside the survey (else None), ``regions`` (M,) the
    95 % region's call against the survey's domain; ``true_error_m`` (M,) the
    horizontal-and-vertical distance to the truth (NaN without truth or estimate);
    ``anchor_indices`` the anchors of the last fresh fix.
    """

    strategy: str
    reference: Reference
    primary: bool
    estimate_enu_m: FloatArray
    fresh: npt.NDArray[np.bool_]
    predicted_error_m: FloatArray
    true_error_m: FloatArray
    anchor_indices: tuple[int, ...]
    covariance_m2: FloatArray
    radius95_m: FloatArray
    crlb_m: FloatArray
    predicted_by: tuple[str, ...]
    outside: tuple[str | None, ...]
    regions: tuple[RegionCall, ...]

    @property
    def name(self) -> str:
        """``STRATEGY/REFERENCE``, e.g. ``CUM/DRL``."""
        return f"{self.strategy}/{self.reference}"


@dataclass(frozen=True)
class Replay:
    """A log replayed: its mission (with a fitted channel, the channel fitted in), ENU origin,
    the anchors in flight order and one track per strategy x reference (primary first).

    Anchors are the log's measurements (a waypoint log) or its readings binned by ``bin_m``
    metres of travel (a continuous log, ``bin_m`` set): ``anchors_enu_m`` (M, 3) ENU metres,
    ``rssi_dbm`` (M,) (a bin's dB mean; uncalibrated dB where the log's are), ``range_m`` (M,)
    metres, ``flight_distance_m`` (M,) flown when the anchor was complete (metres),
    ``true_range_m`` (M,) (NaN where unknown), ``anchor_ids`` (M,) the waypoint index or bin
    number, ``anchor_readings`` (M,) readings in each; ``truth_enu_m`` None when the radio did
    not know it; ``channel_fit`` the channel fitted to a continuous log (None otherwise) and
    ``channel_fitted`` whether the ranges come from it (else from the mission's eq. 1)."""

    log: FieldLog
    mission: Mission
    origin: GeoOrigin
    anchors_enu_m: FloatArray
    rssi_dbm: FloatArray
    range_m: FloatArray
    flight_distance_m: FloatArray
    truth_enu_m: FloatArray | None
    tracks: tuple[EstimatorTrack, ...]
    true_range_m: FloatArray
    anchor_ids: npt.NDArray[np.int64]
    anchor_readings: npt.NDArray[np.int64]
    bin_m: float | None = None
    channel_fit: ChannelFit | None = None
    channel_fitted: bool = False

    @property
    def primary(self) -> EstimatorTrack:
        """The track of the flight's primary strategy x reference."""
        return next(t for t in self.tracks if t.primary)

    @property
    def imported(self) -> dict[str, Any]:
        """The header's ``import`` record of an imported log (rows, lost, below_quality,
        min_quality, rssi_unit, channel), empty for a field log."""
        return dict(self.log.header.get("import") or {})


@dataclass(frozen=True)
class Anchors:
    """What the strategies are fed (see :class:`Replay` for each array)."""

    positions_enu_m: FloatArray
    rssi_dbm: FloatArray
    range_m: FloatArray
    flight_distance_m: FloatArray
    true_range_m: FloatArray
    ids: npt.NDArray[np.int64]
    readings: npt.NDArray[np.int64]


Progress = Callable[[Iterable[int], int], Iterable[int]]
"""Wraps the anchors' loop (iterable, total) to show progress (e.g. a tqdm bar)."""


def no_progress(items: Iterable[int], total: int) -> Iterable[int]:
    """No progress shown: the items as they are."""
    return items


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


def continuous(field_log: FieldLog) -> bool:
    """Whether the log's measurements are readings taken along the path (binned by travel)
    rather than one per waypoint."""
    return field_log.header.get("sampling") == "continuous"


def waypoint_anchors(field_log: FieldLog) -> Anchors:
    """One anchor per measurement, as the live loop fed them."""
    ms = field_log.measurements
    return Anchors(np.array([[m.east_m, m.north_m, m.up_m] for m in ms], dtype=float),
                   np.array([m.rssi_dbm for m in ms], dtype=float),
                   np.array([m.range_m for m in ms], dtype=float),
                   np.array([m.flight_distance_m for m in ms], dtype=float),
                   np.array([np.nan if m.true_range_m is None else m.true_range_m for m in ms],
                            dtype=float),
                   np.array([m.waypoint_index for m in ms], dtype=np.int64),
                   np.ones(len(ms), dtype=np.int64))


def binned_anchors(field_log: FieldLog, mission: Mission,
                   bin_m: float) -> tuple[Anchors, Mission, ChannelFit, bool]:
    """The readings binned by ``bin_m`` metres of travel, the channel fitted to them, the
    mission with the fitted channel when the log's channel is to be fitted (``import.channel``
    ``fit``: no mission, or uncalibrated RSSI; else the mission's eq. 1 gives the ranges) and
    whether it was. The whole flight's fit converts every bin (a post-flight choice)."""
    ms = field_log.measurements
    position = np.array([[m.east_m, m.north_m, m.up_m] for m in ms], dtype=float)
    rssi = np.array([m.rssi_dbm for m in ms], dtype=float)
    flown = np.array([m.flight_distance_m for m in ms], dtype=float)
    # eq. (1) inverted with A = 0 dB, n = 1 (range 10^(-RSSI/10)): a bin's geometric-mean
    # range is then 10^(-mean RSSI / 10), so the bin's dB mean comes back from it
    bins = bin_by_travel(position, 10.0 ** (-rssi / 10.0), bin_m)
    bin_rssi = -10.0 * np.log10(bins.ranges_m)
    last = np.searchsorted(bins.member, bins.index, side="right") - 1
    up = mission.localization.target_up_m
    lo, hi = bins.positions_enu_m[:, :2].min(axis=0), bins.positions_enu_m[:, :2].max(axis=0)
    area_flown = AreaBox((float(lo[0]), float(lo[1])), (1.0, 0.0),
                         float(max(hi[0] - lo[0], 1.0)), float(max(hi[1] - lo[1], 1.0)))
    fit = fit_channel(bins.positions_enu_m, bin_rssi, position, rssi, travel_m(position), up,
                      area_flown)
    fitted = (field_log.header.get("import") or {}).get("channel") == "fit"
    if fitted:
        mission = with_overrides(mission, {
            "radio.tx_power_dbm": fit.a_db, "radio.path_loss.pl0_db": 0.0,
            "radio.path_loss.d0_m": 1.0, "radio.path_loss.exponent": fit.exponent,
            "radio.shadowing_sigma_db": fit.anchor_sigma_db,
            "radio.shadowing_decorrelation_m": (fit.decorrelation_m
                                                if np.isfinite(fit.decorrelation_m) else 0.0)})
    ranges = mission.radio.channel().distance_m(bin_rssi)
    anchors = Anchors(bins.positions_enu_m, bin_rssi, ranges, flown[last],
                      np.full(len(ranges), np.nan), bins.index, bins.readings)
    return anchors, mission, fit, fitted


def sampled_channel_fit(field_log: FieldLog, mission: Mission) -> ChannelFit | None:
    """For a flight sampled continuously (``reading`` records; its measurements are the
    bins), the channel fitted to every kept reading with the bins as anchors, as a check of
    the mission's path loss (None for a waypoint flight, or when the fit finds nothing)."""
    kept = [r for r in field_log.readings if r.kept and r.rssi_dbm is not None]
    if not kept or len(field_log.measurements) < 6:
        return None
    ms = field_log.measurements
    position = np.array([[r.east_m, r.north_m, r.up_m] for r in kept], dtype=float)
    rssi = np.array([r.rssi_dbm for r in kept], dtype=float)
    bins = np.array([[m.east_m, m.north_m, m.up_m] for m in ms], dtype=float)
    lo, hi = position[:, :2].min(axis=0), position[:, :2].max(axis=0)
    area_flown = AreaBox((float(lo[0]), float(lo[1])), (1.0, 0.0),
                         float(max(hi[0] - lo[0], 1.0)), float(max(hi[1] - lo[1], 1.0)))
    try:
        return fit_channel(bins, np.array([m.rssi_dbm for m in ms], dtype=float), position,
                           rssi, travel_m(position), mission.localization.target_up_m,
                           area_flown)
    except FieldLogError as e:
        log.warning("%s: no channel fit of the readings (%s)", field_log.path, e)
        return None


def replay_log(field_log: FieldLog, bin_m: float | None = None,
               progress: Progress = no_progress,
               strategies: tuple[str, ...] | None = None) -> Replay:
    """Re-run every registered strategy (or ``strategies``, which must hold the log's
    primary) x reference over the log's anchors: its measurements, or for a continuous log
    its readings binned by ``bin_m`` metres of travel (default the mission's
    ``localization.bin_m``) with the channel fitted (:func:`binned_anchors`).

    Raises FieldLogError when the log has no measurement.
    """
    if not field_log.measurements:
        raise FieldLogError(f"{field_log.path}: no measurements to analyse "
                            f"({field_log.damaged_lines} damaged lines)")
    mission = log_mission(field_log)
    fit: ChannelFit | None = None
    fitted = False
    if continuous(field_log):
        bin_m = bin_m or mission.localization.bin_m
        anchors, mission, fit, fitted = binned_anchors(field_log, mission, bin_m)
    else:
        anchors = waypoint_anchors(field_log)
        fit = sampled_channel_fit(field_log, mission)
        bin_m = mission.localization.bin_m if fit is not None else None
    loc, channel = mission.localization, mission.radio.channel()
    primary_cfg = field_log.header.get("primary") or {}
    reference: Reference = ("SRL" if primary_cfg.get("reference", loc.reference) == "SRL"
                            else "DRL")
    primary = (str(primary_cfg.get("strategy", loc.strategy)), reference)
    with ThreadPoolExecutor(POSTERIOR_THREADS) as pool:
        localizer = LiveLocalizer(strategies or tuple(STRATEGIES), REFERENCES, primary,
                                  mission.solver(), loc.target_up_m, channel.exponent,
                                  channel.shadowing_sigma_db, mission.domain(), pool)
        return _replay(field_log, mission, localizer, anchors, bin_m, fit, fitted, progress)


def _replay(field_log: FieldLog, mission: Mission, localizer: LiveLocalizer,
            anchors: Anchors, bin_m: float | None, fit: ChannelFit | None, fitted: bool,
            progress: Progress) -> Replay:
    """Every anchor through ``localizer``, the tracks gathered (:func:`replay_log`)."""
    positions, ranges = anchors.positions_enu_m, anchors.range_m
    truth = log_truth(field_log, mission)
    n = len(ranges)
    est: dict[tuple[str, Reference], FloatArray] = {}
    fresh: dict[tuple[str, Reference], npt.NDArray[np.bool_]] = {}
    predicted: dict[tuple[str, Reference], FloatArray] = {}
    covariance: dict[tuple[str, Reference], FloatArray] = {}
    predicted_by: dict[tuple[str, Reference], list[str]] = {}
    outside: dict[tuple[str, Reference], list[str | None]] = {}
    regions: dict[tuple[str, Reference], list[RegionCall]] = {}
    radius: dict[tuple[str, Reference], FloatArray] = {}
    floor: dict[tuple[str, Reference], FloatArray] = {}
    anchors_used: dict[tuple[str, Reference], tuple[int, ...]] = {}
    is_primary: dict[tuple[str, Reference], bool] = {}
    for i in progress(range(n), n):
        p = positions[i]
        for e in localizer.add((float(p[0]), float(p[1]), float(p[2])), float(ranges[i])):
            key = (e.strategy, e.reference)
            if key not in est:
                est[key] = np.full((n, 3), np.nan)
                fresh[key] = np.zeros(n, dtype=bool)
                predicted[key] = np.full(n, np.nan)
                covariance[key] = np.full((n, 2, 2), np.nan)
                predicted_by[key], outside[key], regions[key] = [], [], []
                radius[key] = np.full(n, np.nan)
                floor[key] = np.full(n, np.nan)
                is_primary[key] = e.primary
            est[key][i] = e.step.estimate_enu_m
            fresh[key][i] = bool(e.step.fix.ok)
            if e.predicted_error_m is not None:
                predicted[key][i] = e.predicted_error_m
            if e.covariance_m2 is not None:
                covariance[key][i] = e.covariance_m2
            predicted_by[key].append(e.predicted_by)
            outside[key].append(e.outside)
            regions[key].append(e.region_call)
            if e.radius95_m is not None:
                radius[key][i] = e.radius95_m
            if e.crlb_m is not None:
                floor[key][i] = e.crlb_m
            if bool(e.step.fix.ok):
                sel = e.step.selection
                anchors_used[key] = (tuple(range(i + 1)) if sel is None or sel.indices is None
                                     else tuple(int(k) for k in np.asarray(sel.indices).ravel()))
    tracks = []
    for key, estimates in est.items():
        error = (np.linalg.norm(estimates - truth, axis=1) if truth is not None
                 else np.full(n, np.nan))
        tracks.append(EstimatorTrack(key[0], key[1], is_primary[key],
                                     estimates, fresh[key], predicted[key], error,
                                     anchors_used.get(key, ()), covariance[key], radius[key],
                                     floor[key], tuple(predicted_by[key]), tuple(outside[key]),
                                     tuple(regions[key])))
    tracks.sort(key=lambda t: not t.primary)
    if not continuous(field_log):
        _check_against_log(field_log, tracks)
    return Replay(field_log, mission, log_origin(field_log, mission), positions,
                  anchors.rssi_dbm, ranges, anchors.flight_distance_m, truth, tuple(tracks),
                  anchors.true_range_m, anchors.ids, anchors.readings, bin_m, fit, fitted)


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
