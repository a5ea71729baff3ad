"""The active search's Monte Carlo reads the primary as a flight does (simulate/active/primary.py):
ML-CH's stated 95 % radius in a batch is the live localizer's on the same readings, the region
grown where the cost is not quadratic included."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from companion.config import load_mission
from companion.flight.localizer import LiveLocalizer
from companion.localization import History, Tracker, make_strategy
from companion.localization.area import AreaBox
from companion.localization.ml_channel import fit_channel
from companion.mission import area_corners_enu_m
from companion.simulate.active.primary import SurveyWatch

REPO = Path(__file__).resolve().parents[2]
TRUTHS = np.array([[150.0, 260.0, 0.0], [40.0, 200.0, 0.0], [250.0, 120.0, 0.0]])


def _lawnmower() -> np.ndarray:
    """Three and a half tracks of field.yaml's 300 x 300 m survey at 30 m, every 30 m (ENU)."""
    rows = []
    for k, north in enumerate((0.0, 30.0, 60.0, 90.0)):
        easts = range(0, 301, 30) if k % 2 == 0 else range(300, -1, -30)
        rows += [(e, north, 30.0) for e in easts]
    return np.array(rows[:40], dtype=float)


def test_ml_ch_radius_in_the_monte_carlo_is_the_flights() -> None:
    """Three emitters beyond the tracks flown (where the cost is far from quadratic): after
    every anchor the batch's stated radius equals each row's live one, and the region grew
    beyond the sandwich at some of them (else this would not test the growth)."""
    mission = load_mission(REPO / "missions/field.yaml")
    solver, channel = mission.solver(), mission.radio.channel()
    anchors = _lawnmower()
    rng = np.random.default_rng(11)
    distances = np.linalg.norm(anchors[None] - TRUTHS[:, None], axis=-1)
    ranges = distances * 10 ** (rng.normal(0.0, 4.0, distances.shape) / 20.0)
    batch = (len(TRUTHS),)
    tracker = Tracker(make_strategy("ML-CH"), "DRL", solver, batch, np.zeros(batch))
    area = AreaBox.from_corners(area_corners_enu_m(mission.survey.area()))
    watch = SurveyWatch(tracker, area, channel.exponent, channel.shadowing_sigma_db)
    live = [LiveLocalizer(("ML-CH",), ("DRL",), ("ML-CH", "DRL"), solver, 0.0,
                          channel.exponent, channel.shadowing_sigma_db) for _ in TRUTHS]
    stated = 0
    grew = 0
    for n in range(1, len(anchors) + 1):
        step = tracker.update(History(anchors[:n], ranges[:, :n]))
        radius, _, _ = watch.after(anchors[:n], ranges[:, :n], step, np.ones(batch, bool))
        for row, localizer in enumerate(live):
            estimate = localizer.add(tuple(anchors[n - 1]), float(ranges[row, n - 1]))[0]
            if estimate.radius95_m is None:
                assert np.isnan(radius[row]), (n, row)
                continue
            stated += 1
            np.testing.assert_allclose(radius[row], estimate.radius95_m, rtol=1e-6,
                                       err_msg=f"anchor {n}, row {row}")
        if n >= 12:  # the same fit's region against its sandwich: did it grow here?
            fit = fit_channel(anchors[:n], ranges[:, :n], (step.estimate_enu_m,),
                              np.zeros(batch), area=solver.area,
                              decorrelation_m=solver.decorrelation_m)
            rms = [np.trace(c, axis1=1, axis2=2)
                   for c in (fit.covariance_m2, fit.sandwich_covariance_m2)]
            grew += int((rms[0] > 1.2 * rms[1]).sum())
    assert stated >= 60
    assert grew > 0
