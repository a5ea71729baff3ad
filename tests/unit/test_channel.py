"""Channel model (eq. 1): free-space PL0, noise floor, RSSI sampling and inversion."""

from __future__ import annotations

import numpy as np
import pytest

from companion.channel import PathLossModel, free_space_path_loss_db, noise_floor_dbm


def test_free_space_pl0_at_2_4_ghz_and_1_m() -> None:
    assert free_space_path_loss_db(1.0, 2.4e9) == pytest.approx(40.05, abs=0.01)


def test_noise_floor_of_20_mhz() -> None:
    assert noise_floor_dbm(20e6, 6.0) == pytest.approx(-174 + 73.01 + 6, abs=0.01)


def test_inversion_is_exact_without_shadowing() -> None:
    model = PathLossModel(tx_power_dbm=20, pl0_db=40.05, exponent=2.0)
    d = np.array([1.0, 17.0, 250.0, 4000.0])
    np.testing.assert_allclose(model.distance_m(model.mean_rssi_dbm(d)), d, rtol=1e-12)
    # alpha = 2: ten times the distance costs 20 dB
    assert model.mean_rssi_dbm(10.0) - model.mean_rssi_dbm(100.0) == pytest.approx(20.0)


def test_shadowing_statistics_and_seed() -> None:
    model = PathLossModel(tx_power_dbm=20, pl0_db=40.05, shadowing_sigma_db=4.0)
    a = model.sample_rssi_dbm(np.full(200_000, 100.0), np.random.default_rng(1))
    b = model.sample_rssi_dbm(np.full(200_000, 100.0), np.random.default_rng(1))
    np.testing.assert_array_equal(a, b)
    residual = a - model.mean_rssi_dbm(100.0)
    assert residual.mean() == pytest.approx(0.0, abs=0.05)
    assert residual.std() == pytest.approx(4.0, rel=0.01)


def test_readings_below_noise_floor_are_missing() -> None:
    model = PathLossModel(tx_power_dbm=0, pl0_db=40.05, noise_floor_dbm=-95.0)
    rssi = model.sample_rssi_dbm(np.array([10.0, 1e6]), np.random.default_rng(0))
    assert np.isfinite(rssi[0])
    assert np.isnan(rssi[1])
    assert np.isnan(model.distance_m(rssi)[1])
