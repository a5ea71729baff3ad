"""The result (companion/result.py) and its 95 % region (localization/circular_error.py): the
radius against an independent polar integration of the bivariate normal, the ellipse against
the chi-square quantile, the MGRS reference against the library, and the state texts on
constructed cases."""

from __future__ import annotations

import math

import mgrs
import numpy as np
import pytest
from scipy import integrate, stats

from companion.geo import GeoOrigin, enu_to_wgs84
from companion.localization.circular_error import circle_radius_m, ellipse, inside_ellipse
from companion.localization.plausible_region import BOUNDED, RegionCall
from companion.result import make_result, mgrs_reference, result_text

ORIGIN = GeoOrigin(lat_deg=35.7275, lon_deg=-78.696, alt_m=0.0)
COVARIANCES = [np.array([[100.0, 30.0], [30.0, 20.0]]), np.diag([1.0, 0.01]),
               np.diag([1.0, 1e-4]), np.diag([4.0, 3.0]), np.array([[5.0, -4.0], [-4.0, 5.0]])]


def probability_inside(cov: np.ndarray, radius_m: float) -> float:
    """The oracle: the bivariate normal density integrated over the disc in polar
    coordinates (a formulation independent of the module's)."""
    inv, det = np.linalg.inv(cov), np.linalg.det(cov)

    def density(rho: float, theta: float) -> float:
        x, y = rho * math.cos(theta), rho * math.sin(theta)
        q = inv[0, 0] * x * x + 2 * inv[0, 1] * x * y + inv[1, 1] * y * y
        return rho * math.exp(-0.5 * q) / (2 * math.pi * math.sqrt(det))

    value, _ = integrate.dblquad(density, 0, 2 * math.pi, 0, radius_m, epsabs=1e-10,
                                 epsrel=1e-10)
    return value


@pytest.mark.parametrize("cov", COVARIANCES)
def test_the_circle_holds_95_percent(cov: np.ndarray) -> None:
    assert probability_inside(cov, float(circle_radius_m(cov))) == pytest.approx(0.95, abs=1e-6)


def test_inside_ellipse_holds_95_percent_and_refuses_what_is_not_finite() -> None:
    rng = np.random.default_rng(3)
    covs = np.stack([COVARIANCES[i % len(COVARIANCES)] for i in range(40_000)])
    errors = np.einsum("nij,nj->ni", np.linalg.cholesky(covs), rng.standard_normal((40_000, 2)))
    share = inside_ellipse(errors, covs).mean()
    assert share == pytest.approx(0.95, abs=4 * math.sqrt(0.95 * 0.05 / 40_000))
    # the boundary is the ellipse's own: a point on it is inside, a hair beyond is not
    cov = COVARIANCES[0]
    e = ellipse(cov)
    assert e is not None
    b = math.radians(e.major_bearing_deg)
    major = e.semi_major_m * np.array([math.sin(b), math.cos(b)])
    assert inside_ellipse(0.999999 * major, cov)
    assert not inside_ellipse(1.000001 * major, cov)
    nan_cov = np.full((2, 2), np.nan)
    assert inside_ellipse(np.stack([[0.0, 0.0], [np.nan, 0.0]]),
                          np.stack([nan_cov, cov])).tolist() == [False, False]


def test_radius_limits_and_batches() -> None:
    sigma = 3.0
    # circular: P(R <= r) = 1 - exp(-r^2 / 2 sigma^2)
    assert circle_radius_m(sigma**2 * np.eye(2)) == pytest.approx(
        sigma * math.sqrt(-2 * math.log(0.05)), rel=1e-9)
    # one-dimensional: the normal's two-sided 95 % quantile
    assert circle_radius_m(np.diag([sigma**2, 0.0])) == pytest.approx(
        sigma * stats.norm.ppf(0.975), rel=1e-9)
    assert circle_radius_m(np.zeros((2, 2))) == 0.0
    assert np.isnan(circle_radius_m(np.full((2, 2), np.nan)))
    assert np.isnan(circle_radius_m(np.diag([1.0, -1.0])))
    batch = circle_radius_m(np.stack(COVARIANCES))
    assert batch == pytest.approx([float(circle_radius_m(c)) for c in COVARIANCES], rel=1e-12)


def test_ellipse_axes_and_bearing() -> None:
    quantile = stats.chi2.ppf(0.95, 2)
    north_south = ellipse(np.diag([4.0, 25.0]))  # east variance 4, north 25
    assert north_south is not None
    assert north_south.semi_major_m == pytest.approx(math.sqrt(25 * quantile))
    assert north_south.semi_minor_m == pytest.approx(math.sqrt(4 * quantile))
    assert math.sin(math.radians(north_south.major_bearing_deg)) == pytest.approx(0, abs=1e-9)
    east_west = ellipse(np.diag([25.0, 4.0]))
    assert east_west is not None
    assert east_west.major_bearing_deg == pytest.approx(90.0)
    north_east = ellipse(np.array([[13.0, 12.0], [12.0, 13.0]]))
    assert north_east is not None
    assert north_east.major_bearing_deg == pytest.approx(45.0)
    ring = north_east.outline_enu_m(36)
    # every vertex on the contour x' C^-1 x = chi2_2(0.95)
    inv = np.linalg.inv(np.array([[13.0, 12.0], [12.0, 13.0]]))
    assert np.einsum("ni,ij,nj->n", ring, inv, ring) == pytest.approx(
        np.full(len(ring), quantile))
    assert ellipse(np.full((2, 2), np.nan)) is None


def test_mgrs_reference_is_the_librarys_spaced() -> None:
    lat, lon = 35.72885, -78.69434
    spaced = mgrs_reference(lat, lon)
    assert spaced.replace(" ", "") == mgrs.MGRS().toMGRS(lat, lon, MGRSPrecision=5)
    _, square, easting, northing = spaced.split()
    assert (len(square), len(easting), len(northing)) == (2, 5, 5)
    # the equator at 0 deg E lies in zone 31 (central meridian 3 deg E), 166,021 m easting
    assert mgrs_reference(0.0, 0.0) == "31N AA 66021 00000"


def result(curve: list[float], *, region: RegionCall = BOUNDED, estimate=(150.0, 150.0, 0.0),
           source: str = "fit", error_source: str = "predicted"):
    flown = [30.0 * i for i in range(len(curve))]
    cov = np.diag([16.0, 9.0])
    return make_result(estimator="ML-CH/SRL", estimate_enu_m=estimate, covariance_m2=cov,
                       radius_95_m=float(circle_radius_m(cov)), radius_source=source,
                       region=region, anchors=len(curve), error_m=curve,
                       flight_distance_m=flown, error_source=error_source, threshold_m=20.0,
                       origin=ORIGIN)


def test_no_fix_yet() -> None:
    r = result([math.nan, math.nan], estimate=(math.nan, math.nan, math.nan))
    assert r.state == "no_fix"
    assert r.lat_deg is None
    assert result_text(r).splitlines()[0] == "Emitter: no fix yet"


def test_converging_when_the_error_is_not_held_below_theta() -> None:
    r = result([math.nan, 40.0, 15.0, 25.0])
    assert r.state == "converging"
    assert r.held_since_m is None
    assert result_text(r).splitlines()[0].endswith(", converging")


def test_held_since_the_last_drop_below_theta() -> None:
    r = result([math.nan, 15.0, 30.0, 12.0, 9.0, 11.0])
    assert r.state == "held"
    assert r.held_since_m == 90.0  # below from the fourth measurement on (30 m apart)
    head = result_text(r).splitlines()[0]
    assert head.endswith(", held below 20 m since 90 m")
    lat, lon = enu_to_wgs84((150.0, 150.0, 0.0), ORIGIN)[:2]
    assert head.startswith(f"Emitter: {abs(lat):.5f} N {abs(lon):.5f} W "
                           f"({mgrs_reference(float(lat), float(lon))}), ")


def test_outside_the_survey_names_the_direction_and_the_least_distance() -> None:
    at_edge = result([30.0, 10.0], region=RegionCall("outside", "S", 0.0, keeps_radius=False))
    assert at_edge.state == "outside"
    assert (at_edge.radius_95_m, at_edge.ellipse_95) == (None, None)
    head = result_text(at_edge).splitlines()[0]
    assert head.endswith(", 95 %: not bounded, outside the survey or at its edge, towards S")
    beyond = result([30.0, 10.0], region=RegionCall("outside", "NE", 42.4))
    assert beyond.radius_95_m is not None  # a region bounded beyond the edge keeps its radius
    assert result_text(beyond).splitlines()[0].endswith(
        ", outside the survey, towards NE, at least 42 m beyond its edge")


def test_an_unbounded_region_states_no_radius_and_where_to_fly() -> None:
    r = result([30.0, 10.0], region=RegionCall("unbounded", "N", keeps_radius=False))
    assert (r.state, r.radius_95_m, r.towards) == ("unbounded", None, "N")
    assert result_text(r).splitlines()[0].endswith(
        "95 %: not bounded, unbounded: the readings do not close the region towards N; "
        "fly that way")


def test_an_implausible_estimate_is_no_fix() -> None:
    r = result([30.0, 10.0], region=RegionCall("implausible", "E", keeps_radius=False))
    assert r.state == "implausible"
    assert result_text(r).splitlines()[0] == (
        "Emitter: no plausible fix (the estimate lies far beyond the survey, towards E)")


def test_the_stated_radius_and_its_source_are_shown() -> None:
    radius = float(circle_radius_m(np.diag([16.0, 9.0])))
    lines = result_text(result([10.0], source="fit")).splitlines()
    assert f"95 %: {radius:.1f} m," in lines[0]
    assert lines[-1].startswith("  theta 20 m judged on the 95 % radius (fit): now 10 m")
    truth = result_text(result([10.0], error_source="truth")).splitlines()
    assert truth[-1].startswith("  theta 20 m judged on the true error (simulated radio)")


def test_record_carries_the_text_and_the_ellipse() -> None:
    r = result([10.0], error_source="truth")
    record = r.record()
    assert record["text"] == result_text(r)
    assert record["radius_95_m"] == pytest.approx(float(circle_radius_m(np.diag([16.0, 9.0]))))
    assert record["ellipse_semi_major_m"] == pytest.approx(
        math.sqrt(16 * stats.chi2.ppf(0.95, 2)))
    assert "judged on the true error (simulated radio)" in record["text"]


def test_a_rehearsal_says_what_a_real_flight_would_beside_the_truth() -> None:
    flown = [30.0 * i for i in range(5)]
    common = dict(estimator="ML-CH/SRL", estimate_enu_m=(150.0, 150.0, 0.0),
                  covariance_m2=np.diag([16.0, 9.0]), radius_95_m=9.0, radius_source="fit",
                  region=BOUNDED, anchors=5, error_m=[30.0, 12.0, 8.0, 6.0, 5.0],
                  flight_distance_m=flown, error_source="truth", threshold_m=20.0,
                  origin=ORIGIN)
    held = make_result(**common, radius_curve_m=[90.0, 60.0, 30.0, 15.0, 9.0])
    assert (held.held_since_m, held.radius_held_since_m) == (30.0, 90.0)
    assert result_text(held).splitlines()[-1] == (
        "  without the truth (the 95 % radius, as a real flight judges): held below 20 m "
        "since 90 m")
    never = make_result(**common, radius_curve_m=[171.0] * 5)
    assert result_text(never).splitlines()[-1].endswith(": not held below 20 m")
    # judged on the radius already: no second line
    assert "without the truth" not in result_text(make_result(
        **{**common, "error_source": "predicted"}, radius_curve_m=[9.0] * 5))
