"""Parallel-track planner in ENU."""

from __future__ import annotations

import numpy as np
import pytest

from companion.mission import (
    SurveyArea,
    area_corners_enu_m,
    flight_distance_m,
    parallel_track_enu_m,
    target_grid_enu_m,
)
from tests.unit.conftest import PAPER_AREA


def test_paper_preset_has_121_waypoints_over_300_m() -> None:
    wp = parallel_track_enu_m(PAPER_AREA, 20.0)
    assert wp.shape == (121, 3)
    assert (wp[:, 2] == 20.0).all()
    np.testing.assert_allclose(wp[0], [0, 0, 20])
    np.testing.assert_allclose(wp[10], [300, 0, 20])
    np.testing.assert_allclose(wp[11], [300, 30, 20])  # boustrophedon turn
    np.testing.assert_allclose(wp[-1], [300, 300, 20])
    legs = np.linalg.norm(np.diff(wp, axis=0), axis=1)
    np.testing.assert_allclose(legs, 30.0)
    assert flight_distance_m(wp)[-1] == pytest.approx(3600.0)


@pytest.mark.parametrize(
    ("corner", "first", "second"),
    [("south-west", [0, 0], [30, 0]), ("south-east", [300, 0], [270, 0]),
     ("north-west", [0, 300], [30, 300]), ("north-east", [300, 300], [270, 300])],
)
def test_start_corner(corner: str, first: list[float], second: list[float]) -> None:
    area = SurveyArea(width_m=300, height_m=300, track_spacing_m=30, waypoint_spacing_m=30,
                      start_corner=corner)  # type: ignore[arg-type]
    wp = parallel_track_enu_m(area, 10.0)
    np.testing.assert_allclose(wp[0, :2], first, atol=1e-9)
    np.testing.assert_allclose(wp[1, :2], second, atol=1e-9)


def test_heading_rotates_tracks() -> None:
    area = SurveyArea(width_m=200, height_m=100, track_spacing_m=50, waypoint_spacing_m=100,
                      heading_deg=0.0)
    wp = parallel_track_enu_m(area, 10.0)
    first_leg = wp[1, :2] - wp[0, :2]
    np.testing.assert_allclose(first_leg / np.linalg.norm(first_leg), [0, 1], atol=1e-12)
    corners = area_corners_enu_m(area)
    np.testing.assert_allclose(corners[1], [0, 200], atol=1e-9)


def test_uneven_spacing_is_evened_out_not_exceeded() -> None:
    area = SurveyArea(width_m=100, height_m=45, track_spacing_m=20, waypoint_spacing_m=40)
    wp = parallel_track_enu_m(area, 10.0)
    xs = np.unique(wp[:, 0].round(9))
    ys = np.unique(wp[:, 1].round(9))
    assert len(xs) == 4
    assert np.diff(xs).max() <= 40
    assert len(ys) == 4
    assert ys[-1] == 45


def test_target_grid() -> None:
    grid = target_grid_enu_m(PAPER_AREA, 11)
    assert grid.shape == (121, 3)
    assert set(np.unique(grid[:, 0])) == set(np.arange(0, 301, 30.0))
