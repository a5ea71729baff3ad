"""The result a team acts on: where the emitter is, how sure we are, said the same everywhere.

One :class:`Result` per flight and per moment, of the primary estimator: its position in WGS84
(decimal degrees) and MGRS (1 m grid reference, the form SAR teams read), the 95 % horizontal
error radius and ellipse of its covariance (:mod:`companion.localization.circular_error`), the
state, and the anchors and flight distance behind it. ``fly`` prints :func:`result_text` as its
last line block and logs :meth:`Result.record` as a ``result`` event; ``analyze`` prints it
last, puts it first in ``report.html`` and as a ``result`` feature in its GeoJSON and KML.

States: ``no_fix`` (no estimate yet), ``implausible`` (an estimate beyond the survey's domain:
no fix), ``outside`` (the emitter at or beyond the survey's edge, towards a compass point, at
least ``beyond_m`` beyond it), ``unbounded`` (the readings do not yet close the 95 % region;
it runs out towards a compass point), ``held`` (the error has stayed below theta since
``held_since_m`` of flight: the paper's required-flight-distance rule on the curve so far),
``converging`` (an estimate with a bounded region, not held below theta). The region's call is
:mod:`companion.localization.plausible_region`'s, made where the estimate is made (so fly,
analyze and every export say the same); only a region that stands has a radius and ellipse.
The error judged against theta is the threshold event's: the true error where the radio knows
the truth (simulated), else the 95 % radius, labelled. The radius is the one the estimator
states (``LiveEstimate.radius95_m``: the posterior of every reading about the estimate, or the
circle of ML-CH's own covariance; docs/localization.md, "The 95 % radius"), never the CRLB,
which is a floor.
"""

from __future__ import annotations

import math
import re
from dataclasses import asdict, dataclass, replace
from typing import Any, Literal

import mgrs
import numpy as np
import numpy.typing as npt

from companion.geo import GeoOrigin, enu_to_wgs84
from companion.localization.circular_error import PROBABILITY, Ellipse, ellipse
from companion.localization.metrics import required_flight_distance_m
from companion.localization.plausible_region import RegionCall

State = Literal["no_fix", "implausible", "outside", "unbounded", "converging", "held"]
MGRS_DIGITS = 5
"""Digits of easting and of northing in the grid reference: 5 is 1 m."""
_MGRS = re.compile(r"^(\d{0,2}[A-Z])([A-Z]{2})(\d*)$")


@dataclass(frozen=True, kw_only=True)
class Result:
    """The primary estimate at one moment. Positions: WGS84 degrees and mission ENU metres;
    ``radius_95_m`` is the radius of the circle about the estimate holding the emitter with
    probability 0.95 (None where the estimator states none), from ``radius_source``
    (``posterior``: every reading's likelihood under the mission's channel; ``fit``: ML-CH's
    own covariance); the ellipse is the covariance's 95 % contour. ``anchors`` is the
    size of the anchor set of the newest fix, out of ``measurements`` so far, after
    ``flight_distance_m`` of flight. ``error_source`` (``truth`` or ``predicted``) is what
    ``error_m``, the error judged against ``threshold_m`` (theta), is. ``towards`` (compass
    point) is where the emitter lies (``outside``, ``implausible``) or the region runs out
    (``unbounded``); ``beyond_m`` the least distance beyond the survey's edge (``outside``)."""

    estimator: str
    state: State
    measurements: int
    anchors: int
    flight_distance_m: float
    threshold_m: float
    error_source: str
    error_m: float | None
    lat_deg: float | None = None
    lon_deg: float | None = None
    mgrs: str | None = None
    east_m: float | None = None
    north_m: float | None = None
    radius_95_m: float | None = None
    radius_source: str = "posterior"
    ellipse_95: Ellipse | None = None
    held_since_m: float | None = None
    towards: str | None = None
    beyond_m: float | None = None
    true_error_m: float | None = None
    radius_held_since_m: float | None = None
    """Where the truth judges (a simulated radio): since when (metres flown) the 95 % radius
    has stayed below theta, as a real flight, without the truth, would say; None if not."""
    radius_judged: bool = False
    """Whether the result also states the radius-based judgement (``radius_held_since_m``)."""

    def record(self) -> dict[str, Any]:
        """The result as flat JSON-ready fields (the field log's ``result`` event, the GeoJSON
        feature's properties), with ``text``: :func:`result_text`."""
        data = {k: v for k, v in asdict(self).items() if k != "ellipse_95"}
        e = self.ellipse_95
        data.update(probability=PROBABILITY,
                    ellipse_semi_major_m=None if e is None else e.semi_major_m,
                    ellipse_semi_minor_m=None if e is None else e.semi_minor_m,
                    ellipse_major_bearing_deg=None if e is None else e.major_bearing_deg,
                    text=result_text(self))
        return data


def mgrs_reference(lat_deg: float, lon_deg: float) -> str:
    """The MGRS grid reference of a WGS84 point at 1 m, spaced as read:
    ``17S QV 08530 56325`` (zone and band, 100 km square, easting, northing)."""
    raw = mgrs.MGRS().toMGRS(lat_deg, lon_deg, MGRSPrecision=MGRS_DIGITS)
    if isinstance(raw, bytes):
        raw = raw.decode("ascii")
    match = _MGRS.match(raw)
    if match is None:
        return str(raw)
    zone, square, digits = match.groups()
    half = len(digits) // 2
    return f"{zone} {square} {digits[:half]} {digits[half:]}".strip()


def _finite(value: float | None) -> float | None:
    return None if value is None or not math.isfinite(value) else float(value)


def make_result(*, estimator: str, estimate_enu_m: npt.ArrayLike,
                covariance_m2: npt.ArrayLike | None, radius_95_m: float | None,
                radius_source: str, region: RegionCall,
                anchors: int, error_m: npt.ArrayLike, flight_distance_m: npt.ArrayLike,
                error_source: str, threshold_m: float, origin: GeoOrigin,
                true_error_m: float | None = None,
                radius_curve_m: npt.ArrayLike | None = None) -> Result:
    """The result after the last of ``error_m`` (the curve judged against theta so far, one
    value per measurement, metres, NaN without an estimate) flown at ``flight_distance_m``
    (metres, the same length), for the estimate ``estimate_enu_m`` (3,) (NaN: none yet) with
    its (east, north) covariance (m^2; None or NaN where unknown) and the 95 % radius the
    estimator states for it (metres: the posterior's, or the circle of ML-CH's covariance),
    called ``region`` against the survey's domain. Where the truth judges, ``radius_curve_m``
    (the 95 % radius per measurement, NaN where none) gives the judgement a real flight
    would make beside it."""
    curve = np.asarray(error_m, dtype=float).reshape(-1)
    flown = np.asarray(flight_distance_m, dtype=float).reshape(-1)
    if len(curve) == 0 or len(curve) != len(flown):
        raise ValueError("make_result needs one error and one flight distance per measurement")
    position = np.asarray(estimate_enu_m, dtype=float)
    common = Result(estimator=estimator, state="no_fix", measurements=len(curve),
                    anchors=anchors, flight_distance_m=float(flown[-1]),
                    threshold_m=threshold_m, error_source=error_source,
                    error_m=_finite(float(curve[-1])))
    if not np.isfinite(position).all():
        return common
    geo = enu_to_wgs84(position, origin)
    cov = None if covariance_m2 is None else np.asarray(covariance_m2, dtype=float)
    radius = _finite(radius_95_m)
    held = required_flight_distance_m(curve, flown, threshold_m)
    state: State = (region.region if region.region != "bounded" else
                    "held" if held is not None else "converging")
    stands = region.keeps_radius
    rehearsal = error_source == "truth" and radius_curve_m is not None
    return replace(common, state=state, lat_deg=float(geo[0]), lon_deg=float(geo[1]),
                   mgrs=mgrs_reference(float(geo[0]), float(geo[1])),
                   east_m=float(position[0]), north_m=float(position[1]),
                   radius_95_m=radius if stands else None, radius_source=radius_source,
                   ellipse_95=None if cov is None or not stands else ellipse(cov),
                   held_since_m=held, towards=region.towards, beyond_m=region.beyond_m,
                   true_error_m=_finite(true_error_m), radius_judged=rehearsal,
                   radius_held_since_m=None if not rehearsal else required_flight_distance_m(
                       np.asarray(radius_curve_m, dtype=float).reshape(-1), flown,
                       threshold_m))


def _metres(value_m: float) -> str:
    """Metres as read: one decimal below 10 m, whole metres with thousands separators above."""
    return f"{value_m:.1f} m" if value_m < 10 else f"{value_m:,.0f} m"


def _degrees(lat_deg: float, lon_deg: float) -> str:
    return (f"{abs(lat_deg):.5f} {'N' if lat_deg >= 0 else 'S'} "
            f"{abs(lon_deg):.5f} {'E' if lon_deg >= 0 else 'W'}")


def radius_text(result: Result) -> str:
    """``95 %: 14 m`` (``95 %: not bounded`` where the region does not stand, ``95 %:
    unknown`` when the estimator states none yet)."""
    if result.radius_95_m is None:
        return ("95 %: unknown" if result.state in ("converging", "held") else
                "95 %: not bounded")
    return f"95 %: {_metres(result.radius_95_m)}"


def state_text(result: Result) -> str:
    """``no fix yet``, ``converging``, ``held below 25 m since 1,020 m``, ``outside the survey,
    towards S, at least 40 m beyond its edge``, ``unbounded: the readings do not close the
    region towards N; fly that way`` or ``implausible: far beyond the survey, towards E; no
    fix``."""
    if result.state == "no_fix":
        return "no fix yet"
    if result.state in ("outside", "unbounded", "implausible"):
        return region_text(result.state, result.towards, result.beyond_m)
    if result.state == "held":
        return (f"held below {result.threshold_m:g} m since "
                f"{result.held_since_m or 0.0:,.0f} m")
    return "converging"


def region_text(region: str, towards: str | None, beyond_m: float | None) -> str:
    """The words of a region that is not bounded (:mod:`~companion.localization.
    plausible_region`): ``outside the survey, towards N, at least 40 m beyond its edge``
    (``outside the survey or at its edge, towards N`` where the region reaches back to the
    edge), ``unbounded: the readings do not close the region towards N; fly that way``,
    ``implausible: far beyond the survey, towards E; no fix``."""
    if region == "implausible":
        return f"implausible: far beyond the survey, towards {towards}; no fix"
    if region == "unbounded":
        if towards is None or towards == "every side":
            return "unbounded: the readings do not close the region yet"
        return (f"unbounded: the readings do not close the region towards {towards}; "
                f"fly that way")
    if beyond_m is None or beyond_m < 1.0:
        return f"outside the survey or at its edge, towards {towards}"
    return f"outside the survey, towards {towards}, at least {_metres(beyond_m)} beyond its edge"


def result_text(result: Result) -> str:
    """The result's line block: ``Emitter: 35.72885 N 78.69434 W (17S QV 08530 56325), 95 %:
    14 m, held below 25 m since 1,020 m``, then what stands behind it."""
    behind = (f"{result.estimator}, {result.measurements} measurements, "
              f"{result.flight_distance_m:,.0f} m flown")
    if result.state == "no_fix" or result.lat_deg is None or result.lon_deg is None:
        return f"Emitter: no fix yet\n  {behind}"
    if result.state == "implausible":
        return (f"Emitter: no plausible fix (the estimate lies far beyond the survey, towards "
                f"{result.towards})\n  {behind}")
    e = result.ellipse_95
    shape = ("" if e is None else f"; 95 % ellipse {_metres(e.semi_major_m)[:-2]} x "
             f"{_metres(e.semi_minor_m)} (semi-axes), major axis {e.major_bearing_deg:03.0f} deg")
    judged = ("true error (simulated radio)" if result.error_source == "truth" else
              f"95 % radius ({result.radius_source})")
    now = (_metres(result.error_m) if result.error_m is not None else
           "none" if result.radius_95_m is not None or result.error_source == "truth" else
           "not bounded")
    return (f"Emitter: {_degrees(result.lat_deg, result.lon_deg)} ({result.mgrs}), "
            f"{radius_text(result)}, {state_text(result)}\n"
            f"  {behind}, fix of {result.anchors} anchors{shape}\n"
            f"  theta {result.threshold_m:g} m judged on the {judged}: now {now}"
            f"{_without_truth(result)}")


def _without_truth(result: Result) -> str:
    """A rehearsal's line of what a real flight would say (its radius against theta)."""
    if not result.radius_judged:
        return ""
    said = ("held below " f"{result.threshold_m:g} m since {result.radius_held_since_m:,.0f} m"
            if result.radius_held_since_m is not None else
            f"not held below {result.threshold_m:g} m")
    return f"\n  without the truth (the 95 % radius, as a real flight judges): {said}"
