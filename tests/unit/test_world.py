"""The simulated world (companion/world.py): the shadowing field's correlation, a spot read twice,
today's draws at decorrelation 0, the true eq. (1), the dipole, dropouts and sensitivity, and
``companion simulate`` on missions/realistic.yaml."""

from __future__ import annotations

import csv
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from companion.channel import PathLossModel
from companion.config import load_mission, parse_mission, with_overrides
from companion.radio import make_driver
from companion.radio.driver import RadioContext
from companion.simulate.job import experiments
from companion.simulate.monte_carlo import draw_ranges_m, world_draw
from companion.world import DIPOLE_FLOOR_DB, ShadowingField, SimulatedWorld, dipole_gain_db

REPO = Path(__file__).resolve().parents[2]
CHANNEL = PathLossModel(tx_power_dbm=20.0, pl0_db=40.0, exponent=2.0, shadowing_sigma_db=7.0,
                        noise_floor_dbm=-200.0)


def _mission(**radio: object) -> object:
    return parse_mission({"origin": {"lat_deg": 35.7, "lon_deg": -78.7},
                          "radio": {"shadowing_sigma_db": 5.0,
                                    "simulated_target_enu_m": [120, 80, 0], **radio},
                          "simulation": {"trials": 20, "grid": 2, "seed": 7}})


@pytest.mark.parametrize("distance_m", [0.0, 6.0, 15.0, 30.0, 60.0, 120.0])
def test_field_correlation_is_gudmundson_exponential(distance_m: float) -> None:
    """Over 20,000 realisations the correlation of two readings distance_m apart (in random 3-D
    directions) is exp(-d / 30 m) within 4 standard errors of the estimate (its own sample
    spread: about 0.007 to 0.01), and each reading has sigma 7 dB (1 %)."""
    n, dc, sigma = 20_000, 30.0, 7.0
    rng = np.random.default_rng(11)
    field = ShadowingField.draw(rng, (n,), sigma, dc)
    x = rng.uniform(-200, 200, (n, 1, 3))
    direction = rng.standard_normal((n, 1, 3))
    y = x + distance_m * direction / np.linalg.norm(direction, axis=-1, keepdims=True)
    values = field.db(np.concatenate([x, y], axis=1))  # (n, 2)
    products = values[:, 0] * values[:, 1] / sigma**2
    se = products.std() / math.sqrt(n)
    assert abs(products.mean() - math.exp(-distance_m / dc)) < 4 * se
    assert values.std() == pytest.approx(sigma, rel=0.01)


def test_field_first_realisation_does_not_depend_on_the_batch() -> None:
    """A flight (one realisation) reads the field of trial 0 of a batch with the same key."""
    points = np.random.default_rng(2).uniform(0, 300, (50, 3))
    one = ShadowingField.draw(np.random.default_rng([3, 1, 0]), (), 7.0, 30.0).db(points)
    many = ShadowingField.draw(np.random.default_rng([3, 1, 0]), (40,), 7.0, 30.0).db(points)
    np.testing.assert_allclose(one, many[0], atol=1e-4)
    assert not np.allclose(many[0], many[1])


def test_decorrelation_zero_gives_todays_draws() -> None:
    """Exactly the draws of the i.i.d. model: the lawnmower from (seed, stream, target) and the
    active pattern from (seed, stream, target, 1), inverted with the assumed model."""
    mission = _mission()
    spec = experiments(mission, ("CUM",))["grid"]
    channel = mission.radio.channel()
    for t in range(len(spec.targets_enu_m)):
        true_m = np.linalg.norm(spec.waypoints_enu_m - spec.targets_enu_m[t], axis=1)
        rng = np.random.default_rng([spec.seed, spec.stream, t])
        today = channel.distance_m(channel.sample_rssi_dbm(
            np.broadcast_to(true_m, (spec.trials, len(true_m))), rng))
        np.testing.assert_array_equal(draw_ranges_m(spec, t), today)
    points = np.random.default_rng(0).uniform(0, 300, (spec.trials, 7, 3))
    rng = np.random.default_rng([spec.seed, spec.stream, 1, 1])
    today = channel.sample_rssi_dbm(np.linalg.norm(points - spec.targets_enu_m[1], axis=-1), rng)
    np.testing.assert_array_equal(world_draw(spec, 1, reads=1).rssi_dbm(points), today)


def test_pattern_reads_the_lawnmowers_field() -> None:
    """With correlated shadowing the active search's second set of reads sees the same field:
    at the lawnmower's own waypoints it reads what the lawnmower read."""
    spec = experiments(_mission(shadowing_decorrelation_m=30.0), ("CUM",))["grid"]
    lawn = world_draw(spec, 2).rssi_dbm(spec.waypoints_enu_m)
    again = world_draw(spec, 2, reads=1).rssi_dbm(
        np.broadcast_to(spec.waypoints_enu_m, (spec.trials, *spec.waypoints_enu_m.shape)))
    np.testing.assert_allclose(again, lawn, atol=1e-4)
    # and each trial is its own world
    assert np.std(lawn[0] - lawn[1]) > 1.0


async def test_driver_reads_a_spot_alike_and_trial_zeros_field() -> None:
    """The simulated driver (sample noise 0) read twice at one place reads the same; along the
    survey it reads what the Monte Carlo's trial 0 reads; with decorrelation 0 a place read
    twice reads differently (independent draws, as before)."""
    mission = _mission(shadowing_decorrelation_m=30.0)
    radio = mission.radio
    context = RadioContext(channel=radio.channel(), target_enu_m=radio.simulated_target_enu_m,
                           seed=mission.simulation.seed, world=radio.world())
    driver = make_driver("simulated", {}, context)
    spot = (40.0, 70.0, 20.0)
    first = await driver.read(spot, samples=1, dwell_s=0.0)
    await driver.read((200.0, 10.0, 20.0), samples=1, dwell_s=0.0)
    second = await driver.read(spot, samples=1, dwell_s=0.0)
    assert first.rssi_dbm == second.rssi_dbm
    spec = experiments(mission, ("CUM",))["fixed"]
    expected = world_draw(spec, 0).rssi_dbm(spec.waypoints_enu_m)[0]
    got = [(await driver.read(tuple(wp), samples=1, dwell_s=0.0)).rssi_dbm
           for wp in spec.waypoints_enu_m]
    np.testing.assert_allclose(got, expected, atol=1e-4)

    iid = _mission()
    context = RadioContext(channel=iid.radio.channel(), target_enu_m=(120.0, 80.0, 0.0),
                           seed=7, world=iid.radio.world())
    driver = make_driver("simulated", {}, context)
    a, b = [(await driver.read(spot, samples=1, dwell_s=0.0)).rssi_dbm for _ in range(2)]
    assert a != b


def test_truth_exponent_and_pl0_set_the_mean() -> None:
    """The world's mean is eq. (1) with the truth's n and PL0; the estimators' channel keeps the
    assumed ones, so the range they convert to is off as eq. (1) says."""
    radio = _mission(truth={"exponent": 4.0, "pl0_db": 10.0}).radio
    world, assumed = radio.world(), radio.channel()
    d = np.array([5.0, 40.0, 300.0])
    receivers = np.stack([d, np.zeros(3), np.zeros(3)], axis=-1)
    mean = world.mean_rssi_dbm(receivers, np.zeros(3))
    np.testing.assert_allclose(mean, 20.0 - (10.0 + 40.0 * np.log10(d)))
    assert assumed.exponent == 2.0
    assert assumed.pl0_db == pytest.approx(40.05, abs=0.01)
    # 10 + 40 log10 d = 40.05 + 20 log10 d'  =>  d' = 10^((10 - 40.05) / 20) d^2
    np.testing.assert_allclose(assumed.distance_m(mean),
                               10 ** ((10.0 - assumed.pl0_db) / 20.0) * d**2)
    # left out, the truth is as assumed
    plain = _mission().radio
    assert plain.world().channel == plain.channel()


def test_dipole_pattern() -> None:
    """Unit gain at the horizon, the floor overhead (the null), -3 dB near 39 deg of elevation,
    the textbook [cos(pi/2 sin e) / cos e]^2 between, the same above and below."""
    assert dipole_gain_db(np.array(100.0), np.array(0.0)) == 0.0
    assert dipole_gain_db(np.array(0.0), np.array(40.0)) == DIPOLE_FLOOR_DB
    assert dipole_gain_db(np.array(1e-9), np.array(40.0)) == DIPOLE_FLOOR_DB
    elevation = np.radians(np.array([10.0, 39.0, 45.0, 60.0, 80.0]))
    h, v = np.cos(elevation), np.sin(elevation)
    textbook = 20 * np.log10(np.cos(np.pi / 2 * np.sin(elevation)) / np.cos(elevation))
    np.testing.assert_allclose(dipole_gain_db(h, v), np.maximum(textbook, DIPOLE_FLOOR_DB),
                               atol=1e-9)
    np.testing.assert_allclose(dipole_gain_db(h, -v), dipole_gain_db(h, v))
    assert dipole_gain_db(np.array(1.0), np.tan(np.radians(39.0))) == pytest.approx(-3.0,
                                                                                      abs=0.1)


def test_dipole_world_drops_overhead() -> None:
    """A receiver 40 m straight above the emitter reads 40 dB (the floor) below an isotropic
    one, and the same at the horizon."""
    dipole = SimulatedWorld(channel=CHANNEL, antenna=dipole_gain_db)
    iso = SimulatedWorld(channel=CHANNEL)
    receivers = np.array([[0.0, 0.0, 40.0], [40.0, 0.0, 0.0]])
    target = np.zeros(3)
    np.testing.assert_allclose(dipole.mean_rssi_dbm(receivers, target)
                               - iso.mean_rssi_dbm(receivers, target), [DIPOLE_FLOOR_DB, 0.0])


def test_dropouts_within_binomial_error() -> None:
    """10 % of 200,000 readings lost, within 4 binomial standard errors (0.07 %); none lost
    with dropout_pct 0; the two sets of reads of one world drop different readings."""
    world = SimulatedWorld(channel=CHANNEL, dropout_pct=10.0)
    receivers = np.random.default_rng(1).uniform(0, 300, (2000, 3))
    lost = np.isnan(world.draw(np.zeros(3), field_key=(1,), batch=(100,)).rssi_dbm(receivers))
    n, p = lost.size, 0.10
    assert abs(lost.mean() - p) < 4 * math.sqrt(p * (1 - p) / n)
    other = np.isnan(world.draw(np.zeros(3), field_key=(1,), reads_key=(1, 1),
                                batch=(100,)).rssi_dbm(receivers))
    assert (lost != other).mean() > 0.1
    kept = SimulatedWorld(channel=CHANNEL).draw(np.zeros(3), field_key=(1,), batch=(100,))
    assert not np.isnan(kept.rssi_dbm(receivers)).any()


def test_sensitivity_loses_weak_readings() -> None:
    """Below radio.truth.sensitivity_dbm a reading is NaN; null is the receiver noise floor."""
    radio = _mission(shadowing_sigma_db=0.0, truth={"sensitivity_dbm": -70.0}).radio
    world = radio.world()
    # free space from 20 dBm: -70 dBm at 10^((20 + 70 - 40.05) / 20) = 314 m
    receivers = np.array([[100.0, 0, 0], [300.0, 0, 0], [330.0, 0, 0], [1000.0, 0, 0]])
    rssi = world.draw(np.zeros(3), field_key=(0,)).rssi_dbm(receivers)
    np.testing.assert_array_equal(np.isnan(rssi), [False, False, True, True])
    default = _mission().radio
    assert default.world().channel.noise_floor_dbm == default.channel().noise_floor_dbm


def test_realistic_mission_world() -> None:
    """missions/realistic.yaml: free space assumed, n = 4, 7 dB over 30 m, dipole, 10 %."""
    mission = load_mission(REPO / "missions" / "realistic.yaml")
    world, assumed = mission.radio.world(), mission.radio.channel()
    assert (assumed.exponent, world.channel.exponent) == (2.0, 4.0)
    assert (world.channel.shadowing_sigma_db, world.decorrelation_m) == (7.0, 30.0)
    assert world.antenna is dipole_gain_db
    assert (world.dropout_pct, mission.flight.altitude_m, mission.radio.sample_rate_hz) == (
        10.0, 40.0, 30.0)
    at_waypoints = {"simulation.trials": 200, "radio.sample_rate_hz": 0}  # one reading each
    spec = experiments(with_overrides(mission, at_waypoints), ("ML",))["fixed"]
    lost = np.isnan(draw_ranges_m(spec, 0))
    assert 0.10 <= lost.mean() < 0.5  # the dropouts, and the far corners below the floor


def test_simulate_realistic_end_to_end(tmp_path: Path) -> None:
    """`companion simulate missions/realistic.yaml` in a subprocess (few trials, the active
    search included, so at the waypoints: it does not sample continuously; its primary ML, as
    it re-estimates per trial with ML or ML-PL0) writes its summary with finite RMSEs."""
    out = tmp_path / "out"
    r = subprocess.run([sys.executable, "-m", "companion.cli", "simulate",
                        "missions/realistic.yaml", "--trials", "6", "--grid", "2",
                        "--strategies", "CUM,ML", "--workers", "1", "--no-figures",
                        "--sample-rate", "0", "--search", "active", "--primary", "ML",
                        "--out", str(out)], cwd=REPO,
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert "active search" in r.stdout
    with (out / "summary.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert {row["strategy"] for row in rows} == {"CUM", "ML"}
    assert all(math.isfinite(float(row["long_term_rmse_m"])) for row in rows)
    assert (out / "active_search.csv").exists()
