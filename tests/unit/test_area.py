"""The survey rectangle as a constraint: inside test, clipping, rotation."""

from __future__ import annotations

import numpy as np
import pytest

from companion.localization.area import AreaBox
from companion.mission import SurveyArea, area_corners_enu_m


def _box(heading_deg: float) -> AreaBox:
    return AreaBox.from_corners(area_corners_enu_m(SurveyArea(
        width_m=300, height_m=200, track_spacing_m=30, waypoint_spacing_m=30,
        heading_deg=heading_deg)))


def test_unrotated_box_contains_and_clips() -> None:
    box = _box(90.0)
    assert box.width_m == pytest.approx(300)
    assert box.height_m == pytest.approx(200)
    pts = np.array([[10.0, 10.0, 5.0], [310.0, 50.0, 5.0], [-1.0, -1.0, 5.0]])
    assert box.contains(pts).tolist() == [True, False, False]
    np.testing.assert_allclose(box.clip(pts), [[10, 10, 5], [300, 50, 5], [0, 0, 5]], atol=1e-9)


def test_rotated_box_round_trips_local_coordinates() -> None:
    box = _box(30.0)
    corners = area_corners_enu_m(SurveyArea(width_m=300, height_m=200, track_spacing_m=30,
                                            waypoint_spacing_m=30, heading_deg=30.0))
    np.testing.assert_allclose(box.to_local(corners), [[0, 0], [300, 0], [300, 200], [0, 200]],
                               atol=1e-9)
    centre = corners.mean(axis=0)
    assert bool(box.contains(centre))
    outside = centre + 500 * np.asarray(box.across)
    clipped = box.clip(outside)
    assert bool(box.contains(clipped))
    assert box.to_local(clipped)[1] == pytest.approx(200)
