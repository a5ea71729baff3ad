"""ENU <-> WGS84 and the simulated radio driver."""

from __future__ import annotations

import math

import numpy as np
import pytest

from companion.config import parse_mission
from companion.errors import ConfigError
from companion.geo import GeoOrigin, enu_to_wgs84, wgs84_to_enu
from companion.radio import make_driver
from companion.radio.driver import RadioContext
from companion.simulate.job import experiments
from companion.simulate.monte_carlo import draw_ranges_m

ORIGIN = GeoOrigin(lat_deg=35.7275, lon_deg=-78.6960, alt_m=100.0)


def test_enu_round_trip_and_scale() -> None:
    enu = np.array([[300.0, 0, 20], [0, 300, 20], [-50, 75, 0]])
    geo = enu_to_wgs84(enu, ORIGIN)
    np.testing.assert_allclose(wgs84_to_enu(geo[:, 0], geo[:, 1], geo[:, 2], ORIGIN), enu,
                               atol=1e-6)
    # 300 m north is about 300 / 111 km of latitude
    assert geo[1, 0] - ORIGIN.lat_deg == pytest.approx(300 / 110_950, rel=0.01)
    assert geo[0, 2] == pytest.approx(120.0, abs=0.01)


MISSION = parse_mission({
    "origin": {"lat_deg": 35.7, "lon_deg": -78.7},
    "radio": {"shadowing_sigma_db": 3.0, "simulated_target_enu_m": [120, 80, 0]},
    "simulation": {"trials": 5, "targets": "fixed", "seed": 42},
})


def _context() -> RadioContext:
    return RadioContext(channel=MISSION.radio.channel(),
                        target_enu_m=MISSION.radio.simulated_target_enu_m,
                        seed=MISSION.simulation.seed)


async def test_simulated_driver_draws_simulate_trial_zero() -> None:
    driver = make_driver("simulated", {}, _context())
    spec = experiments(MISSION, ("CUM",))["fixed"]
    expected = draw_ranges_m(spec, 0)[0]
    channel = MISSION.radio.channel()
    got = []
    for wp in spec.waypoints_enu_m:
        reading = await driver.read(tuple(wp), samples=1, dwell_s=0.0)
        got.append(float(channel.distance_m(reading.rssi_dbm)))
    np.testing.assert_allclose(got, expected, rtol=1e-12)
    await driver.close()


async def test_sample_noise_averages_over_samples() -> None:
    driver = make_driver("simulated", {"sample_noise_db": 2.0}, _context())
    reading = await driver.read((0.0, 0.0, 20.0), samples=16, dwell_s=0.0)
    assert reading.samples == 16
    assert math.isfinite(reading.rssi_dbm)
    assert reading.usable


def test_unknown_driver_and_option() -> None:
    with pytest.raises(ConfigError, match=r"radio\.driver: unknown driver 'hackrf'"):
        make_driver("hackrf", {}, _context())
    with pytest.raises(ConfigError, match=r"radio\.options\.gain_db: unknown option"):
        make_driver("simulated", {"gain_db": 3}, _context())
