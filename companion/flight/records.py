"""What the flight loop logs and prints for a measurement: its field-log records (the
measurement and every strategy's estimate) and its console line.

Positions are ENU metres about the mission origin, WGS84 degrees where named ``_deg``;
``truth_enu_m`` is the emitter's ENU position where the radio knows it (the simulated radio),
else None. Pure functions: the loop (:mod:`companion.flight.runner`) writes what they return.
"""

from __future__ import annotations

from datetime import UTC, datetime
from typing import Any

import numpy as np
import numpy.typing as npt

from companion import __version__
from companion.config import Mission
from companion.fieldlog import Estimate, Measurement
from companion.flight.localizer import LiveEstimate
from companion.flight.sampler import SampledBin
from companion.flight.types import Home, Position
from companion.geo import GeoOrigin, enu_to_wgs84
from companion.radio import RadioReading
from companion.result import region_text

TruthEnu = npt.NDArray[np.float64] | None
"""The emitter's ENU position (3,) in metres where the radio knows it, else None."""


def utc_now() -> str:
    """ISO 8601 UTC time with milliseconds."""
    return datetime.now(UTC).isoformat(timespec="milliseconds")


def _range_to_truth_m(enu_m: tuple[float, float, float], truth_enu_m: TruthEnu) -> float | None:
    """Metres from ``enu_m`` to the emitter, or None where the truth is not known."""
    return None if truth_enu_m is None else float(np.linalg.norm(np.asarray(enu_m) -
                                                                 truth_enu_m))


def waypoint_measurement(*, waypoint_index: int, position: Position,
                         enu_m: tuple[float, float, float], reading: RadioReading,
                         range_m: float, flight_distance_m: float,
                         truth_enu_m: TruthEnu) -> Measurement:
    """The measurement of one reading taken at the recorded ``position`` (ENU ``enu_m``)
    nearest a waypoint; ``range_m`` is eq. (1) inverted, ``flight_distance_m`` the survey's
    length to that waypoint (metres)."""
    return Measurement(
        waypoint_index=waypoint_index, t_mono_s=position.t_mono_s, t_utc=utc_now(),
        lat_deg=position.lat_deg, lon_deg=position.lon_deg, alt_rel_m=position.alt_rel_m,
        east_m=enu_m[0], north_m=enu_m[1], up_m=enu_m[2], rssi_dbm=reading.rssi_dbm,
        range_m=range_m, samples=reading.samples, flight_distance_m=flight_distance_m,
        true_range_m=_range_to_truth_m(enu_m, truth_enu_m))


def bin_measurement(b: SampledBin, waypoint_index: int, truth_enu_m: TruthEnu) -> Measurement:
    """The measurement of one bin of continuous readings, logged under the waypoint flown
    towards."""
    enu = b.position_enu_m
    return Measurement(
        waypoint_index=waypoint_index, t_mono_s=b.t_mono_s, t_utc=utc_now(),
        lat_deg=b.lat_deg, lon_deg=b.lon_deg, alt_rel_m=b.alt_rel_m, east_m=enu[0],
        north_m=enu[1], up_m=enu[2], rssi_dbm=b.rssi_dbm, range_m=b.range_m,
        samples=b.readings, flight_distance_m=b.flight_distance_m,
        true_range_m=_range_to_truth_m(enu, truth_enu_m))


def true_error_m(est: LiveEstimate, truth_enu_m: TruthEnu) -> float | None:
    """Metres from the estimate to the emitter; None without an estimate or the truth."""
    position = est.step.estimate_enu_m
    if truth_enu_m is None or not bool(np.isfinite(position).all()):
        return None
    return float(np.linalg.norm(position - truth_enu_m))


def threshold_error_m(primary: LiveEstimate, truth_enu_m: TruthEnu) -> tuple[float | None, str]:
    """The error held against theta and where it comes from: the truth where the radio knows
    it, otherwise the 95 % radius of the estimate (the error is below it with probability
    0.95; never the CRLB, a floor), so labelled (``truth`` or ``predicted``)."""
    if truth_enu_m is not None:
        return true_error_m(primary, truth_enu_m), "truth"
    has = bool(np.isfinite(primary.step.estimate_enu_m).all())
    return (primary.radius95_m if has else None), "predicted"


def estimate_record(measurement_index: int, est: LiveEstimate, origin: GeoOrigin,
                    truth_enu_m: TruthEnu) -> Estimate:
    """The field-log record of one strategy x reference's estimate after a measurement."""
    position = est.step.estimate_enu_m
    has = bool(np.isfinite(position).all())
    geo = enu_to_wgs84(position, origin) if has else None
    return Estimate(
        measurement_index=measurement_index, strategy=est.strategy, reference=est.reference,
        primary=est.primary, ok=bool(est.step.fix.ok), held=bool(est.step.held) and has,
        no_fix=est.no_fix_reason, east_m=float(position[0]) if has else None,
        north_m=float(position[1]) if has else None,
        up_m=float(position[2]) if has else None,
        lat_deg=float(geo[0]) if geo is not None else None,
        lon_deg=float(geo[1]) if geo is not None else None,
        predicted_error_m=est.predicted_error_m if has else None,
        true_error_m=true_error_m(est, truth_enu_m),
        radius95_m=est.radius95_m if has else None,
        covariance_m2=(est.covariance_m2.tolist()
                       if has and est.covariance_m2 is not None else None),
        predicted_by=est.predicted_by if has else None,
        crlb_m=est.crlb_m if has else None, region=est.region if has else None,
        towards=est.towards if has else None, beyond_m=est.beyond_m if has else None)


def progress_line(waypoint_index: int, planned_waypoints: int, distance_m: float,
                  rssi_dbm: float, primary: LiveEstimate, truth_enu_m: TruthEnu, *,
                  bin_number: int | None = None) -> str:
    """The console line of a measurement: waypoint (with continuous sampling the bin, 1-based,
    and the waypoint flown towards), flight distance (m), RSSI (dBm), the primary's estimate
    (ENU m), its error where the truth is known, its 95 % radius (``r95``, ``fit`` for
    ML-CH's own covariance), the CRLB of its fix (``crlb``, a floor) and what a region that
    is not bounded says (docs/localization.md, "Reading the console")."""
    position = primary.step.estimate_enu_m
    has = bool(np.isfinite(position).all())
    true_error = true_error_m(primary, truth_enu_m)
    est = f"({position[0]:7.1f}, {position[1]:7.1f})" if has else "no fix yet"
    err = "" if true_error is None else f" err {true_error:6.1f} m"
    source = " fit" if primary.predicted_by == "fit" else ""
    bound = "" if primary.radius95_m is None else f" r95 {primary.radius95_m:5.1f} m{source}"
    if primary.crlb_m is not None:
        bound += f" crlb {primary.crlb_m:5.1f} m"
    where = (f"wp {waypoint_index + 1:4d}/{planned_waypoints}" if bin_number is None else
             f"bin {bin_number:5d} to wp {waypoint_index + 1}/{planned_waypoints}")
    return (f"{where} {distance_m:7.0f} m  "
            f"RSSI {rssi_dbm:6.1f} dBm  {primary.strategy}/{primary.reference} "
            f"{est}{err}{bound}{region_words(primary) if has else ''}")


def region_words(primary: LiveEstimate) -> str:
    """What the console adds for a region that is not bounded: `` r95 not bounded, outside
    the survey or at its edge, towards N`` (result.region_text)."""
    if primary.region == "bounded":
        return ""
    unbounded = "" if primary.radius95_m is not None else " r95 not bounded,"
    return f"{unbounded} {region_text(primary.region, primary.towards, primary.beyond_m)}"


PHASE_LINES = {"connected": "autopilot found: {autopilot} on {url}",
               "uploaded": "mission uploaded and verified: {waypoints} waypoints",
               "mission_started": "armed; taking off and flying the survey",
               "took_off": "armed; took off to {alt_rel_m:g} m"}
"""The console line of each step before the first waypoint, from its event's detail."""


def phase_line(name: str, detail: dict[str, Any]) -> str | None:
    """The console line of event ``name`` when it is a step before the first waypoint."""
    template = PHASE_LINES.get(name)
    return None if template is None else template.format(**detail)


def flight_header(mission: Mission, origin: GeoOrigin, home: Home, autopilot: str,
                  strategy: str, reference: str, control: str) -> dict[str, Any]:
    """The field log's header of a flight (docs/fieldlog.md): the tool, the start (UTC), the
    validated mission, the ENU origin and home (WGS84, metres AMSL), the autopilot, the
    primary estimator and the control mode."""
    return {"tool_version": __version__, "started_utc": utc_now(),
            "mission": mission.model_dump(mode="json"),
            "origin": {"lat_deg": origin.lat_deg, "lon_deg": origin.lon_deg,
                       "alt_m": origin.alt_m},
            "home": {"lat_deg": home.lat_deg, "lon_deg": home.lon_deg,
                     "alt_m": home.alt_amsl_m},
            "autopilot": autopilot, "primary": {"strategy": strategy, "reference": reference},
            "control": control}
