"""The active-search planner: inside the area and geofence, legs from the ellipse, order, batch."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from companion.config import parse_mission
from companion.errors import ConfigError
from companion.localization.area import AreaBox
from companion.mission import SurveyArea, area_corners_enu_m
from companion.search import ActiveSearch, left_pattern, plan_pattern, should_replan

ALT = 20.0
REPO = Path(__file__).resolve().parents[2]


def _box(heading_deg: float = 90.0, width_m: float = 300.0, height_m: float = 300.0) -> AreaBox:
    return AreaBox.from_corners(area_corners_enu_m(SurveyArea(
        width_m=width_m, height_m=height_m, track_spacing_m=30, waypoint_spacing_m=30,
        heading_deg=heading_deg)))


def _random_covariance(rng: np.random.Generator, n: int) -> np.ndarray:
    angle = rng.uniform(0, np.pi, n)
    sig = np.exp(rng.uniform(np.log(0.5), np.log(200.0), (n, 2)))
    rot = np.stack([np.stack([np.cos(angle), -np.sin(angle)], -1),
                    np.stack([np.sin(angle), np.cos(angle)], -1)], -2)
    return rot @ (sig[:, :, None] ** 2 * np.eye(2)) @ np.swapaxes(rot, -1, -2)


def _random_points(rng: np.random.Generator, box: AreaBox, n: int) -> np.ndarray:
    """Points in local coordinates from well outside to inside, many near corners."""
    uv = rng.uniform(-0.5, 1.5, (n, 2)) * [box.width_m, box.height_m]
    corner = rng.integers(0, 2, (n // 3, 2)) * [box.width_m, box.height_m]
    uv[: n // 3] = corner + rng.normal(0, 10, (n // 3, 2))
    en = box.from_local(uv)
    return np.concatenate([en, np.zeros((n, 1))], axis=-1)


@pytest.mark.parametrize("heading_deg", [90.0, 30.0, 200.0, 333.0])
def test_never_a_waypoint_outside_the_area(heading_deg: float) -> None:
    rng = np.random.default_rng(int(heading_deg))
    box = _box(heading_deg, 300, 180)
    params = ActiveSearch(leg_points=int(rng.integers(2, 8)))
    n = 3000
    pattern = plan_pattern(_random_points(rng, box, n), _random_covariance(rng, n),
                           _random_points(rng, box, n), ALT, box, params)
    wp = pattern.waypoints_enu_m
    assert wp.shape == (n, params.waypoint_count, 3)
    assert np.all(np.isfinite(wp))
    assert np.all(box.contains(wp, margin_m=1e-6))
    assert np.all(wp[..., 2] == ALT)


@pytest.mark.parametrize("heading_deg", [90.0, 47.0])
def test_geofence_respected_inside_the_area(heading_deg: float) -> None:
    rng = np.random.default_rng(7)
    box = _box(heading_deg)
    home = np.array([-20.0, -10.0, 0.0])
    radius = 250.0  # cuts the far corner of the 300 m square off
    n = 3000
    pattern = plan_pattern(_random_points(rng, box, n), _random_covariance(rng, n),
                           _random_points(rng, box, n), ALT, box, ActiveSearch(),
                           home_enu_m=home, geofence_m=radius)
    wp = pattern.waypoints_enu_m
    assert np.all(box.contains(wp, margin_m=1e-6))
    assert np.all(np.linalg.norm(wp[..., :2] - home[:2], axis=-1) <= radius + 1e-6)


def test_geofence_moves_a_point_to_the_nearest_allowed_point() -> None:
    box = _box()
    home = np.array([0.0, 0.0, 0.0])
    # a far-corner estimate with a tiny ellipse: every waypoint outside the 200 m disc is moved
    # to the nearest point of square and disc: on the arc, radially
    params = ActiveSearch(leg_points=3, min_half_leg_m=1.0)
    pattern = plan_pattern([290.0, 290.0, 0.0], np.eye(2) * 0.01, [0.0, 0.0, 0.0], ALT, box,
                           params, home_enu_m=home, geofence_m=200.0)
    raw = np.array([[290.0, 289.0], [290.0, 290.0], [290.0, 291.0], [289.0, 290.0],
                    [291.0, 290.0]])
    radial = 200.0 * raw / np.linalg.norm(raw, axis=-1, keepdims=True)
    got = pattern.waypoints_enu_m[:, :2]
    assert np.linalg.norm(got, axis=-1) == pytest.approx(200.0)
    gaps = np.linalg.norm(got[:, None, :] - radial[None], axis=-1).min(axis=-1)
    np.testing.assert_allclose(gaps, 0.0, atol=1e-9)


def test_leg_sizes_follow_the_ellipse_and_the_floor() -> None:
    box = _box(width_m=2000, height_m=2000)
    est = np.array([1000.0, 1000.0, 0.0])
    angle = np.deg2rad(30.0)
    major = np.array([np.cos(angle), np.sin(angle)])
    minor = np.array([-np.sin(angle), np.cos(angle)])
    cov = 40.0**2 * np.outer(major, major) + 2.0**2 * np.outer(minor, minor)
    params = ActiveSearch(leg_points=5, uncertainty_sigmas=3.0)
    pattern = plan_pattern(est, cov, [1000.0, 0.0, 0.0], ALT, box, params)
    legs = {tuple(np.round(np.abs(a), 9)): h
            for a, h in zip(pattern.axes_enu, pattern.half_legs_m, strict=True)}
    assert legs[tuple(np.round(np.abs(major), 9))] == pytest.approx(120.0)  # 3 sigma
    assert legs[tuple(np.round(np.abs(minor), 9))] == pytest.approx(ALT)  # floor: the height
    assert sorted(pattern.sigmas_m) == pytest.approx([2.0, 40.0])
    # the middle point of each leg is over the estimate (closest approach), spacing even
    wp = pattern.waypoints_enu_m
    np.testing.assert_allclose(wp[2, :2], est[:2], atol=1e-9)
    np.testing.assert_allclose(wp[7, :2], est[:2], atol=1e-9)
    for leg in (wp[:5, :2], wp[5:, :2]):
        steps = np.linalg.norm(np.diff(leg, axis=0), axis=-1)
        np.testing.assert_allclose(steps, steps[0])
    # the ceiling and an explicit floor
    capped = plan_pattern(est, cov * 100, [0.0, 0.0, 0.0], ALT, box,
                          ActiveSearch(max_half_leg_m=150.0, min_half_leg_m=50.0,
                                       uncertainty_sigmas=3.0))
    assert sorted(capped.half_legs_m) == pytest.approx([60.0, 150.0])


def test_unusable_covariance_gives_the_longest_legs_east_and_north() -> None:
    box = _box(width_m=1000, height_m=1000)
    est = np.array([500.0, 500.0, 0.0])
    params = ActiveSearch(max_half_leg_m=100.0)
    for cov in (np.full((2, 2), np.nan), np.zeros((2, 2)), np.array([[4.0, 2.0], [2.0, 1.0]])):
        pattern = plan_pattern(est, cov, [0.0, 500.0, 0.0], ALT, box, params)
        np.testing.assert_allclose(pattern.half_legs_m, [100.0, 100.0])
        assert {tuple(np.abs(a)) for a in pattern.axes_enu} == {(1.0, 0.0), (0.0, 1.0)}
        assert np.all(np.isnan(pattern.sigmas_m))


def test_nan_estimate_gives_a_nan_pattern() -> None:
    box = _box()
    pattern = plan_pattern([[np.nan, np.nan, 0.0], [100.0, 100.0, 0.0]], np.eye(2) * 25.0,
                           [0.0, 0.0, 0.0], ALT, box, ActiveSearch())
    assert np.all(np.isnan(pattern.waypoints_enu_m[0]))
    assert np.all(np.isnan(pattern.centre_enu_m[0]))
    assert np.all(np.isfinite(pattern.waypoints_enu_m[1]))


def test_order_starts_at_the_end_nearest_the_start() -> None:
    box = _box(width_m=1000, height_m=1000)
    est = np.array([500.0, 500.0, 0.0])
    cov = np.diag([30.0**2, 10.0**2])  # major axis east (90 m), minor north (30 m)
    params = ActiveSearch(leg_points=3, uncertainty_sigmas=3.0)
    # start due north of the estimate: the north end of the north-south leg is nearest
    p = plan_pattern(est, cov, [500.0, 600.0, 0.0], ALT, box, params).waypoints_enu_m
    np.testing.assert_allclose(p[:3, :2], [[500, 530], [500, 500], [500, 470]], atol=1e-9)
    # then the east-west leg from its end nearer (500, 470): both are equally near, either
    assert {tuple(p[3, :2].round(6)), tuple(p[5, :2].round(6))} == {(410.0, 500.0),
                                                                     (590.0, 500.0)}
    # start east: the east-west leg first, from its east end; then the north-south leg
    p = plan_pattern(est, cov, [700.0, 510.0, 0.0], ALT, box, params).waypoints_enu_m
    np.testing.assert_allclose(p[:3, :2], [[590, 500], [500, 500], [410, 500]], atol=1e-9)
    # it finished at (410, 500), equidistant again; start slightly south instead
    p = plan_pattern(est, cov, [700.0, 490.0, 0.0], ALT, box, params).waypoints_enu_m
    np.testing.assert_allclose(p[0, :2], [590, 500], atol=1e-9)
    # the nearest end of all candidates is where the pattern starts
    rng = np.random.default_rng(3)
    starts = np.concatenate([rng.uniform(0, 1000, (200, 2)), np.zeros((200, 1))], -1)
    covs = _random_covariance(rng, 200)
    pat = plan_pattern(est, covs, starts, ALT, box, params)
    ends = pat.waypoints_enu_m[:, [0, 2, 3, 5], :2]
    gaps = np.linalg.norm(ends - starts[:, None, :2], axis=-1)
    np.testing.assert_allclose(gaps[:, 0], gaps.min(axis=-1))
    # and the second leg starts at its end nearer to the first leg's finish
    finish = pat.waypoints_enu_m[:, 2, :2]
    g3 = np.linalg.norm(pat.waypoints_enu_m[:, 3, :2] - finish, axis=-1)
    g5 = np.linalg.norm(pat.waypoints_enu_m[:, 5, :2] - finish, axis=-1)
    assert np.all(g3 <= g5 + 1e-9)


def test_batched_equals_per_element() -> None:
    rng = np.random.default_rng(11)
    box = _box(58.0)
    shape = (4, 6)
    n = 24
    est = _random_points(rng, box, n)
    est[5] = np.nan
    cov = _random_covariance(rng, n)
    cov[7] = np.nan
    start = _random_points(rng, box, n)
    home = np.array([5.0, -5.0, 0.0])
    params = ActiveSearch(leg_points=4)
    batch = plan_pattern(est.reshape(*shape, 3), cov.reshape(*shape, 2, 2),
                         start.reshape(*shape, 3), ALT, box, params, home, 280.0)
    assert batch.waypoints_enu_m.shape == (*shape, 8, 3)
    for i in range(n):
        one = plan_pattern(est[i], cov[i], start[i], ALT, box, params, home, 280.0)
        j = np.unravel_index(i, shape)
        for field in ("waypoints_enu_m", "centre_enu_m", "axes_enu", "half_legs_m",
                      "sigmas_m"):
            np.testing.assert_array_equal(getattr(batch, field)[j], getattr(one, field))


def test_should_replan() -> None:
    params = ActiveSearch(trigger_error_m=30.0)
    got = should_replan(np.array([10.0, 29.9, 30.0, np.nan, np.inf]), params)
    assert got.tolist() == [True, True, False, False, False]
    assert not bool(should_replan(None, params))
    assert bool(should_replan(5.0, params))
    box = _box()
    inside = should_replan([5.0, 5.0, 5.0], params, area=box,
                           estimate_enu_m=[[10.0, 10.0, 0.0], [-10.0, 10.0, 0.0],
                                           [np.nan, np.nan, 0.0]])
    assert inside.tolist() == [True, False, False]


def test_left_pattern() -> None:
    box = _box()
    params = ActiveSearch(fallback_factor=2.0, min_half_leg_m=0.0, uncertainty_sigmas=1.0)
    pattern = plan_pattern([150.0, 150.0, 0.0], np.diag([30.0**2, 10.0**2]), [0.0, 0.0, 0.0],
                           ALT, box, params)
    assert sorted(pattern.half_legs_m) == pytest.approx([10.0, 30.0])
    estimates = np.array([[150.0, 150.0, 0.0],     # on the centre
                          [150.0, 209.0, 0.0],     # 59 m away, reach 60 m: stays
                          [150.0, 211.0, 0.0],     # 61 m: left
                          [np.nan, np.nan, 0.0],   # no fix: did not leave
                          [305.0, 150.0, 0.0]])    # outside the area (and far)
    assert left_pattern(estimates, pattern, box, params).tolist() == [
        False, False, True, False, True]
    near_edge = plan_pattern([295.0, 150.0, 0.0], np.diag([30.0**2, 10.0**2]),
                             [0.0, 0.0, 0.0], ALT, box, params)
    assert bool(left_pattern([301.0, 150.0, 0.0], near_edge, box, params))  # close, outside
    nan_pattern = plan_pattern([np.nan, np.nan, 0.0], np.eye(2), [0.0, 0.0, 0.0], ALT, box,
                               params)
    assert not bool(left_pattern([150.0, 150.0, 0.0], nan_pattern, box, params))


def test_an_estimate_found_outside_replans_there_within_the_geofence() -> None:
    box = _box()
    params = ActiveSearch(trigger_error_m=30.0, min_half_leg_m=0.0, uncertainty_sigmas=4.0)
    south = [[150.0, -120.0, 0.0]]
    # outside the area: no re-plan unless the estimator itself found it outside
    assert should_replan([5.0], params, area=box, estimate_enu_m=south).tolist() == [False]
    assert should_replan([5.0], params, area=box, estimate_enu_m=south,
                         outside=[True]).tolist() == [True]
    home = np.array([150.0, 150.0, 0.0])
    pattern = plan_pattern(south[0], np.diag([20.0**2, 20.0**2]), [150.0, 0.0, 0.0], ALT, None,
                           params, home, 250.0)
    wp = pattern.waypoints_enu_m
    # centred on the estimate, not moved into the survey; never beyond the geofence
    assert np.all(wp[:, 1] < 0.0)
    assert np.linalg.norm(wp[:, :2] - home[:2], axis=1).max() <= 250.0 + 1e-9
    assert np.linalg.norm(wp[:, :2] - home[:2], axis=1).max() == pytest.approx(250.0)
    # an estimate staying near it has not left, though it lies outside the survey
    assert not bool(left_pattern([150.0, -110.0, 0.0], pattern, None, params))
    assert bool(left_pattern([150.0, -110.0, 0.0], pattern, box, params))
    assert bool(left_pattern([150.0, 150.0, 0.0], pattern, None, params))


def test_parameters_are_checked() -> None:
    with pytest.raises(ValueError, match="leg_points"):
        ActiveSearch(leg_points=1)
    with pytest.raises(ValueError, match="max_half_leg_m"):
        ActiveSearch(max_half_leg_m=0.0)


def test_mission_search_section() -> None:
    origin = {"lat_deg": 35.7275, "lon_deg": -78.696}
    mission = parse_mission({"origin": origin, "search": {"mode": "active", "leg_points": 7,
                                                          "min_half_leg_m": 25}})
    assert mission.search.mode == "active"
    assert mission.search.active() == ActiveSearch(leg_points=7, min_half_leg_m=25.0)
    assert parse_mission({"origin": origin}).search.mode == "lawnmower"
    with pytest.raises(ConfigError, match=r"^search\.leg_points: must be >= 2, got 1$"):
        parse_mission({"origin": origin, "search": {"leg_points": 1}})
    with pytest.raises(ConfigError, match=r"^search\.mode: must be one of"):
        parse_mission({"origin": origin, "search": {"mode": "spiral"}})


def test_fly_refuses_active_search_in_observe_control(tmp_path: Path) -> None:
    r = subprocess.run([sys.executable, "-m", "companion.cli", "fly", "missions/paper.yaml",
                        "--search", "active", "--control", "observe",
                        "--log", str(tmp_path / "f.jsonl")],
                       cwd=REPO, capture_output=True, text=True, timeout=120)
    assert r.returncode == 2
    assert r.stderr.strip() == ("ConfigError: search.mode: active search re-plans the flight, "
                                "which observe control cannot; use --control mission or guided")
    assert not (tmp_path / "f.jsonl").exists()
