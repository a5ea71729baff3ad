"""Fixtures for the localization core tests: the paper's lawnmower and an LLS oracle."""

from __future__ import annotations

import numpy as np
import pytest

from companion.mission import SurveyArea, parallel_track_enu_m

PAPER_AREA = SurveyArea(width_m=300, height_m=300, track_spacing_m=30, waypoint_spacing_m=30)


@pytest.fixture
def lawnmower() -> np.ndarray:
    """The paper's 121 waypoints, ENU metres, 20 m up."""
    return parallel_track_enu_m(PAPER_AREA, 20.0)


def lls_oracle(anchors: np.ndarray, ranges: np.ndarray, ref: int, target_up: float) -> np.ndarray:
    """Eqs. (5)-(8) written out literally with explicit A and b, solved by np.linalg.lstsq,
    in the horizontal plane with the target altitude known."""
    h_sq = ranges**2 - (anchors[:, 2] - target_up) ** 2
    xy = anchors[:, :2]
    rows = [k for k in range(len(xy)) if k != ref]
    a = 2.0 * (xy[rows] - xy[ref])
    b = (h_sq[ref] - h_sq[rows]) + (xy[rows] ** 2).sum(axis=1) - (xy[ref] ** 2).sum()
    sol, *_ = np.linalg.lstsq(a, b, rcond=None)
    return np.array([sol[0], sol[1], target_up])
