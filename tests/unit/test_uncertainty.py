"""The honest 95 % radius (localization.uncertainty): it holds the emitter in about 95 % of
simulated flights per estimator family, where the CRLB read as an error bar does not."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from companion.config import load_mission
from companion.flight.localizer import LiveLocalizer
from companion.localization import History, SolverOptions, Tracker, make_strategy
from companion.localization.area import AreaBox
from companion.localization.bounds import (
    covariance_bound_m2,
    fisher_information,
    horizontal_covariance_m2,
)
from companion.localization.circular_error import circle_radius_m
from companion.localization.uncertainty import (
    ErrorModel,
    error_model,
    posterior_error,
    predicted_error,
    shared_predicted_error,
)
from companion.simulate.job import experiments
from companion.simulate.monte_carlo import draw_ranges_m

MISSIONS = Path(__file__).resolve().parents[2] / "missions"
TRIALS = 200


def coverage(mission_name: str, strategy: str, at: tuple[int, ...]) -> dict[int, tuple[float,
                                                                                  float]]:
    """(posterior, CRLB circle) coverage over TRIALS flights to the mission's fixed target,
    at the anchors ``at`` (1-based)."""
    mission = load_mission(MISSIONS / mission_name)
    mission = mission.model_copy(update={"simulation": mission.simulation.model_copy(
        update={"trials": TRIALS, "targets": "fixed", "seed": 3})})
    spec = experiments(mission, (strategy,), ("DRL",))["fixed"]
    model = error_model(spec.channel.exponent, spec.channel.shadowing_sigma_db,
                        make_strategy(strategy))
    ranges = draw_ranges_m(spec, 0)  # (trials, N)
    truth = spec.targets_enu_m[0]
    tracker = Tracker(make_strategy(strategy), "DRL", spec.solver, (TRIALS,), truth[2])
    out = {}
    for n in range(1, max(at) + 1):
        history = History(spec.anchors_enu_m[:n], ranges[:, :n])
        step = tracker.update(history)
        if n in at:
            error = np.linalg.norm((step.estimate_enu_m - truth)[:, :2], axis=-1)
            radius = predicted_error(history, step.estimate_enu_m, spec.solver,
                                     model).radius95_m
            crlb = circle_radius_m(horizontal_covariance_m2(
                spec.anchors_enu_m[:n], step.estimate_enu_m, model.exponent, model.sigma_db))
            out[n] = (float(np.mean(error <= radius)), float(np.mean(error <= crlb)))
    return out


def test_lls_cum_radius_covers_where_the_crlb_does_not() -> None:
    """LLS-CUM at the paper's 0.1 dB: its fix lies several bounds from the truth, so the
    CRLB circle holds it far less often than 95 %; the posterior's radius about 95 %."""
    for posterior, crlb in coverage("paper.yaml", "CUM", (62, 121)).values():
        assert 0.90 <= posterior <= 0.99
        assert crlb < 0.80


@pytest.mark.parametrize("strategy", ["ML", "ML-PL0"])
def test_ml_radius_covers_at_field_shadowing(strategy: str) -> None:
    """ML and ML-PL0 at the field mission's 4 dB, after two tracks and at the end."""
    for posterior, _ in coverage("field.yaml", strategy, (33, 121)).values():
        assert 0.90 <= posterior <= 0.99


def test_circle_radius_matches_sampled_normals() -> None:
    """The circle holding 95 % of N(0, C): against 200,000 draws per covariance (an oracle),
    and the closed forms 2.448 sqrt(l) (round) and 1.960 sqrt(l) (flat)."""
    covs = np.array([[[9.0, 2.0], [2.0, 1.0]], [[4.0, 0.0], [0.0, 4.0]], [[1.0, 0.0], [0.0, 0.0]]])
    radius = circle_radius_m(covs)
    rng = np.random.default_rng(5)
    for cov, r in zip(covs, radius, strict=True):
        draws = rng.multivariate_normal([0.0, 0.0], cov, 200_000)
        assert np.mean(np.linalg.norm(draws, axis=1) <= r) == pytest.approx(0.95, abs=0.003)
    assert radius[1] == pytest.approx(2.0 * np.sqrt(-2.0 * np.log(0.05)), rel=1e-4)
    assert radius[2] == pytest.approx(1.95996, rel=1e-4)


def test_posterior_of_a_far_estimate_reaches_it() -> None:
    """An estimate 30 m from where the readings put the emitter gets a radius of about 30 m,
    and no shadowing gives 0."""
    anchors = np.array([[x, y, 20.0] for x in range(0, 301, 60) for y in range(0, 301, 60)])
    truth = np.array([150.0, 150.0, 0.0])
    ranges = np.linalg.norm(anchors - truth, axis=1)
    model = ErrorModel(exponent=2.0, sigma_db=0.1)
    far = posterior_error(anchors, ranges, truth + [30.0, 0.0, 0.0], model, SolverOptions(),
                          truth)
    assert 29.0 < float(far.radius95_m) < 31.5
    none = posterior_error(anchors, ranges, truth, ErrorModel(exponent=2.0, sigma_db=0.0),
                           SolverOptions())
    assert float(none.radius95_m) == 0.0


def test_live_estimates_carry_the_radius_and_the_floor() -> None:
    """The flight's localizer labels the posterior, gives radius95_m and keeps the CRLB;
    along the first track (anchors on one line) it states no radius, though ML has fixes."""
    mission = load_mission(MISSIONS / "field.yaml")
    channel = mission.radio.channel()
    localizer = LiveLocalizer(("ML", "CUM"), ("DRL",), ("ML", "DRL"), mission.solver(), 0.0,
                              channel.exponent, channel.shadowing_sigma_db)
    rng = np.random.default_rng(2)
    truth = np.array([120.0, 170.0, 0.0])
    first_track = []
    for x, y in [(x, y) for y in (0.0, 60.0, 120.0) for x in range(0, 301, 30)]:
        anchor = np.array([x, y, 30.0])
        rng_m = np.linalg.norm(anchor - truth) * 10 ** (rng.normal(0, 4.0) / 20.0)
        estimates = localizer.add((x, y, 30.0), float(rng_m))
        if y == 0.0:
            first_track.append(estimates[0])
    assert any(e.step.fix.ok for e in first_track)
    assert all(e.radius95_m is None and e.predicted_error_m is None for e in first_track)
    primary = estimates[0]
    assert primary.primary
    assert primary.predicted_by == "posterior"
    assert primary.radius95_m is not None
    assert primary.crlb_m is not None
    assert primary.predicted_error_m is not None
    assert primary.covariance_m2 is not None
    assert primary.radius95_m > primary.predicted_error_m > 0


def test_one_shared_posterior_gives_each_estimate_its_own_circle() -> None:
    """The flight's trackers share one posterior (shared_predicted_error): each estimate's
    radius is the one predicted_error gives it alone, to the grid's interpolation."""
    mission = load_mission(MISSIONS / "field.yaml")
    solver = mission.solver()
    rng = np.random.default_rng(5)
    anchors = np.array([[x, y, 30.0] for y in (0.0, 60.0, 120.0) for x in range(0, 301, 30)])
    truth = np.array([140.0, 90.0, 0.0])
    ranges = np.linalg.norm(anchors - truth, axis=1) * 10 ** (rng.normal(0, 4.0, len(anchors))
                                                              / 20.0)
    steps = {}
    for strategy in ("CUM", "ML", "WLLS", "FML"):
        tracker = Tracker(make_strategy(strategy), "DRL", solver)
        for n in range(1, len(anchors) + 1):
            steps[strategy] = tracker.update(History(anchors[:n], ranges[:n]))
    model = error_model(2.0, 4.0, make_strategy("ML"))
    history = History(anchors, ranges)
    estimates = np.array([s.estimate_enu_m for s in steps.values()])
    shared = shared_predicted_error(history, estimates, solver, model)
    alone = [predicted_error(history, s.estimate_enu_m, solver, model) for s in steps.values()]
    np.testing.assert_allclose(shared.radius95_m, [float(a.radius95_m) for a in alone],
                               rtol=1e-3)
    assert len(set(np.round(shared.radius95_m, 1))) == len(steps)  # each about its own fix


def test_three_anchors_on_a_line_state_no_radius() -> None:
    """Three anchors on a line, the emitter off it: the readings cannot tell its side, so
    no radius is stated (the posterior's shape would be the prior's), alone or shared; a
    fourth anchor off the line gives one that holds the emitter."""
    anchors = np.array([[0.0, 0.0, 30.0], [30.0, 0.0, 30.0], [60.0, 0.0, 30.0],
                        [60.0, 30.0, 30.0]])
    truth = np.array([40.0, -80.0, 0.0])
    ranges = np.linalg.norm(anchors - truth, axis=1)
    model = ErrorModel(exponent=2.0, sigma_db=1.0)
    mirror = truth * [1.0, -1.0, 1.0]  # where a fix on the other side would put it
    for area in (None, AreaBox((-100.0, -150.0), (1.0, 0.0), 300.0, 300.0)):
        options = SolverOptions(area=area)
        line = History(anchors[:3], ranges[:3])
        assert np.isnan(predicted_error(line, mirror, options, model).radius95_m)
        assert np.isnan(shared_predicted_error(line, mirror[None], options, model)
                        .radius95_m).all()
        four = predicted_error(History(anchors, ranges), truth, options, model)
        assert 0.0 < float(four.radius95_m) < 60.0


def posterior_radius_by_brute_force(anchors: np.ndarray, ranges: np.ndarray,
                                    estimate: np.ndarray, beta: float,
                                    area: AreaBox | None) -> float:
    """The 95 % radius about ``estimate`` of the posterior on a 1 m grid over 900 x 800 m
    (the prior: flat in the area grown by 5 % of its shorter side, or everywhere): the
    oracle the compiled window must match."""
    east, north = np.meshgrid(np.arange(-300.0, 600.0), np.arange(-400.0, 400.0),
                              indexing="ij")
    inside = np.ones(east.shape, dtype=bool)
    if area is not None:
        local = area.to_local(np.stack([east, north, np.zeros_like(east)], axis=-1))
        grow = 0.05 * min(area.width_m, area.height_m)
        inside = ((local[..., 0] >= -grow) & (local[..., 0] <= area.width_m + grow)
                  & (local[..., 1] >= -grow) & (local[..., 1] <= area.height_m + grow))
    cost = np.zeros(east.shape)
    for anchor, rho in zip(anchors, ranges, strict=True):
        d = np.sqrt((east - anchor[0]) ** 2 + (north - anchor[1]) ** 2 + anchor[2] ** 2)
        cost += (np.log(rho) - np.log(d)) ** 2
    weight = np.where(inside, np.exp(-(cost - cost[inside].min()) / (2 * beta**2)), 0.0)
    dist = np.hypot(east - estimate[0], north - estimate[1]).ravel()
    order = np.argsort(dist)
    held = np.cumsum(weight.ravel()[order]) / weight.sum()
    return float(dist[order][np.searchsorted(held, 0.95)])


@pytest.mark.parametrize("area", [None, AreaBox((-50.0, -150.0), (1.0, 0.0), 400.0, 300.0)])
def test_the_window_holds_both_mirror_images_of_a_nearly_straight_row(
        area: AreaBox | None) -> None:
    """A row of anchors along y = 0 with two just off it (spread 3.6 m) and the emitter at
    y = -100, inside the prior on both sides (no area, or a survey the row runs through):
    the likelihood has a second mode at the mirror image y = +100, and the estimate sits
    there (a fix on the wrong side). The window about that mode, 8 CRLB sigmas, misses the
    true side, which holds more than half the mass; the stated radius must reach it, as the
    posterior on a fine grid over the whole prior does."""
    anchors = np.array([[x, 0.0, 30.0] for x in range(0, 301, 30)]
                       + [[0.0, 10.0, 30.0], [300.0, 10.0, 30.0]])
    truth, estimate = np.array([150.0, -100.0, 0.0]), np.array([150.0, 100.0, 0.0])
    ranges = np.linalg.norm(anchors - truth, axis=1)
    model = ErrorModel(exponent=2.0, sigma_db=1.0)
    bound = covariance_bound_m2(fisher_information(anchors, estimate, 2.0, 1.0))
    assert 8.0 * np.sqrt(np.linalg.eigvalsh(bound)[-1]) < 100.0  # the mode's window alone
    radius = float(predicted_error(History(anchors, ranges), estimate, SolverOptions(area=area),
                                   model).radius95_m)
    assert radius > float(np.linalg.norm(truth - estimate))
    oracle = posterior_radius_by_brute_force(anchors, ranges, estimate, model.beta, area)
    assert radius == pytest.approx(oracle, rel=0.03)
