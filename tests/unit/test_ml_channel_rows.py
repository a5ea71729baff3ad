"""ML-CH in a Monte Carlo batch fits each row once per update: with the survey area, or without
it once the row has found the emitter outside (``ChannelProblem.solve(only=)``). It fitted every
row both ways as soon as one row was released, the main cost of ``companion simulate
--strategies all`` on edge targets."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from companion.localization import History, NoFix, SolverOptions, Tracker, make_strategy
from companion.localization.area import AreaBox
from companion.localization.ml_channel import ChannelProblem
from companion.mission import SurveyArea, area_corners_enu_m, parallel_track_enu_m

SURVEY = SurveyArea(width_m=300, height_m=300, track_spacing_m=30, waypoint_spacing_m=30)
AREA = AreaBox.from_corners(area_corners_enu_m(SURVEY))


def _ranges(anchors: np.ndarray, target: np.ndarray, trials: int, seed: int = 5) -> np.ndarray:
    """Ranges (trials, S), metres, of a world of exponent 3 (the assumed 2) with 3 dB
    independent shadowing: the channel ML-CH fits."""
    shadow_db = np.random.default_rng(seed).normal(0.0, 3.0, (trials, len(anchors)))
    d = np.linalg.norm(anchors - target, axis=1)
    return 10.0 ** ((30.0 * np.log10(d) - shadow_db) / 20.0)


def test_only_fits_those_rows_and_leaves_the_others_unfitted() -> None:
    anchors = parallel_track_enu_m(SURVEY, 20.0)
    ranges = _ranges(anchors, np.array([150.0, -60.0, 0.0]), 12)
    starts = (np.tile([150.0, 150.0, 0.0], (12, 1)),)
    chosen = np.arange(12) % 3 == 0
    whole = ChannelProblem.of(anchors, ranges, 0.0).solve(starts, area=AREA,
                                                          decorrelation_m=0.0)
    part = ChannelProblem.of(anchors, ranges, 0.0).solve(starts, area=AREA, decorrelation_m=0.0,
                                                         only=chosen)
    assert whole.ok.all()
    np.testing.assert_array_equal(part.position_enu_m[chosen], whole.position_enu_m[chosen])
    np.testing.assert_array_equal(part.outside[chosen], whole.outside[chosen])
    np.testing.assert_array_equal(part.covariance_m2[chosen], whole.covariance_m2[chosen])
    assert (part.no_fix[~chosen] == NoFix.TOO_FEW_ANCHORS).all()
    assert np.isnan(part.position_enu_m[~chosen]).all()


def test_a_batch_fits_each_row_once_per_update(monkeypatch: pytest.MonkeyPatch) -> None:
    """An emitter south of the survey: most rows are released (found outside) during the
    flight; every update still fits each row once, and the estimates are each row's own."""
    anchors = parallel_track_enu_m(SURVEY, 20.0)
    trials = 16
    ranges = _ranges(anchors, np.array([150.0, -60.0, 0.0]), trials)
    fitted: list[int] = []
    solve = ChannelProblem.solve

    def counted(self: ChannelProblem, *args: Any, **kwargs: Any) -> Any:
        only = kwargs.get("only")
        fitted.append(len(self.z_t) if only is None else int(np.count_nonzero(only)))
        return solve(self, *args, **kwargs)

    monkeypatch.setattr(ChannelProblem, "solve", counted)
    options = SolverOptions(area=AREA)
    batch = Tracker(make_strategy("ML-CH"), "DRL", options, (trials,))
    released = 0
    for n in range(1, len(anchors) + 1):
        fitted.clear()
        step = batch.update(History(anchors[:n], ranges[:, :n]))
        if n >= 3:
            assert sum(fitted) == trials, f"update {n} fitted {fitted} rows of {trials}"
        released = int(np.count_nonzero(batch.strategy._released))
    assert released >= trials // 2
    monkeypatch.setattr(ChannelProblem, "solve", solve)
    for row in (0, 7):  # a row in a batch is the same row alone
        alone = Tracker(make_strategy("ML-CH"), "DRL", options, (1,))
        for n in range(1, len(anchors) + 1):
            single = alone.update(History(anchors[:n], ranges[row:row + 1, :n]))
        np.testing.assert_allclose(single.estimate_enu_m[0], step.estimate_enu_m[row],
                                   rtol=0, atol=1e-9)
