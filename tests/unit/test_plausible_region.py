"""The 95 % region called against the survey's domain: bounded where it lies in the survey grown
by its reach, outside when it runs out through (or lies beyond) the edge the estimate is at,
unbounded when it runs out elsewhere, implausible for an estimate far beyond the survey."""

from __future__ import annotations

import math

import numpy as np
import pytest

from companion.localization.area import AreaBox
from companion.localization.plausible_region import MIN_REACH_M, SurveyDomain

SURVEY = AreaBox((0.0, 0.0), (1.0, 0.0), 400.0, 300.0)  # 400 m east x 300 m north
DOMAIN = SurveyDomain.around(SURVEY)


def test_the_domain_reaches_half_the_longer_side_and_stops_at_the_geofence() -> None:
    assert DOMAIN.reach_m == 200.0
    assert SurveyDomain.around(AreaBox((0.0, 0.0), (1.0, 0.0), 1000.0, 100.0)).reach_m == 500.0
    assert SurveyDomain.around(AreaBox((0.0, 0.0), (1.0, 0.0), 50.0, 50.0)).reach_m == (
        MIN_REACH_M)
    fenced = SurveyDomain.around(SURVEY, fence_m=150.0)
    assert (fenced.reach_m, fenced.far_m) == (150.0, 150.0)


def test_a_region_inside_the_domain_is_bounded_and_keeps_its_radius() -> None:
    call = DOMAIN.call((200.0, 150.0), np.diag([400.0, 100.0]), 45.0)
    assert (call.region, call.keeps_radius) == ("bounded", True)
    # reaching 150 m beyond the edge is still inside the 200 m reach
    assert DOMAIN.call((200.0, 150.0), None, 300.0).region == "bounded"


def test_the_hundred_kilometre_ellipse_at_the_north_edge_is_outside_towards_north() -> None:
    # the far-emitter fit of issue 23: pinned to the north edge, flat along north-south
    cov = np.array([[42_675.0 ** 2 / 5.991, 0.0], [0.0, 213_821.0 ** 2 / 5.991]])
    call = DOMAIN.call((147.0, 300.0), cov, 172_120.0)
    assert (call.region, call.towards, call.beyond_m, call.keeps_radius) == (
        "outside", "N", 0.0, False)


def test_a_region_wholly_beyond_an_edge_is_outside_with_the_least_distance() -> None:
    call = DOMAIN.call((200.0, 420.0), np.diag([100.0, 100.0]), 24.5)
    assert (call.region, call.towards) == ("outside", "N")
    assert call.beyond_m == pytest.approx(120.0 - math.sqrt(5.991 * 100.0))
    assert call.keeps_radius  # bounded in the domain: the radius stands


def test_the_estimators_own_outside_call_is_kept() -> None:
    call = DOMAIN.call((410.0, 150.0), np.diag([100.0, 100.0]), 24.5, outside_towards="E")
    assert (call.region, call.towards) == ("outside", "E")


def test_a_region_running_out_away_from_the_estimates_edge_is_unbounded() -> None:
    # an estimate in the middle, its region running out east-west (the anchors in one column)
    cov = np.diag([700.0 ** 2 / 5.991, 30.0 ** 2 / 5.991])
    call = DOMAIN.call((200.0, 150.0), cov, 700.0)
    assert (call.region, call.towards) == ("unbounded", "W and E")
    assert not call.keeps_radius


def test_an_estimate_far_beyond_the_survey_is_implausible() -> None:
    call = DOMAIN.call((155_000.0, 150.0), np.diag([1e6, 1e6]), 2_000.0)
    assert (call.region, call.towards, call.keeps_radius) == ("implausible", "E", False)
    # within far_m it is an estimate, outside
    far = DOMAIN.call((200.0, 300.0 + 900.0), None, None)
    assert (far.region, far.towards, far.beyond_m) == ("outside", "N", 900.0)


def test_no_estimate_is_no_call() -> None:
    assert DOMAIN.call((math.nan, math.nan), None, None).region == "bounded"


def test_an_estimator_that_tests_outside_is_not_second_guessed_at_the_edge() -> None:
    # ML-CH held to the area: an edge fit its own test kept inside, early in a flight, its
    # region running out: unbounded (fly on), not a false "outside"
    cov = np.array([[42_675.0 ** 2 / 5.991, 0.0], [0.0, 213_821.0 ** 2 / 5.991]])
    call = DOMAIN.call((147.0, 0.0), cov, 172_120.0, tested=True)
    assert (call.region, call.keeps_radius) == ("unbounded", False)
    # its own outside call still stands
    assert DOMAIN.call((147.0, -60.0), cov, 172_120.0, "S", tested=True).region == "outside"
