"""The measurement core against IQ of known power: tones, band-limited noise, clipping."""

from __future__ import annotations

import math

import numpy as np
import pytest

from companion.errors import ConfigError
from companion.radio.iq_power import (
    Calibration,
    MeasureSettings,
    band_power_dbfs,
    clipped_fraction,
)

FS_HZ = 1.024e6
BW_HZ = 200e3
N = 64 * 1024


def tone(power_dbfs: float, freq_hz: float, n: int = N, phase: float = 0.3) -> np.ndarray:
    """A complex tone of mean power ``power_dbfs`` (|x|^2 = 10^(dBFS/10))."""
    amplitude = 10 ** (power_dbfs / 20)
    t = np.arange(n) / FS_HZ
    return amplitude * np.exp(1j * (2 * np.pi * freq_hz * t + phase))


def band_noise(power_dbfs: float, bandwidth_hz: float, seed: int = 1) -> np.ndarray:
    """Complex Gaussian noise confined to +-bandwidth_hz/2, scaled to exactly ``power_dbfs``."""
    rng = np.random.default_rng(seed)
    spectrum = np.fft.fft(rng.normal(size=N) + 1j * rng.normal(size=N))
    spectrum[np.abs(np.fft.fftfreq(N, 1 / FS_HZ)) > bandwidth_hz / 2] = 0
    x = np.fft.ifft(spectrum)
    return x * math.sqrt(10 ** (power_dbfs / 10) / np.mean(np.abs(x) ** 2))


def measure(x: np.ndarray, offset_hz: float = 0.0) -> float:
    return band_power_dbfs(x, sample_rate_hz=FS_HZ, bandwidth_hz=BW_HZ, offset_hz=offset_hz)


@pytest.mark.parametrize("freq_hz", [12_345.0, -61_000.0, 85_000.0])
def test_tone_power_within_0_2_db(freq_hz: float) -> None:
    assert measure(tone(-30.0, freq_hz)) == pytest.approx(-30.0, abs=0.2)


def test_band_limited_noise_power_within_0_2_db() -> None:
    assert measure(band_noise(-40.0, 0.9 * BW_HZ)) == pytest.approx(-40.0, abs=0.2)


def test_offset_channel_is_measured_about_its_own_centre() -> None:
    x = tone(-20.0, 250e3 + 30e3)
    assert measure(x, offset_hz=250e3) == pytest.approx(-20.0, abs=0.2)


def test_signal_two_bandwidths_out_of_band_is_rejected_by_30_db() -> None:
    noise = band_noise(-80.0, FS_HZ)  # a floor, so the rejected power is finite
    inside = measure(tone(-20.0, 50e3) + noise)
    outside = measure(tone(-20.0, 2 * BW_HZ) + noise)
    assert inside - outside > 30.0


def test_dc_spike_is_excluded() -> None:
    floor = band_noise(-50.0, FS_HZ)
    lo_leak = np.full(N, 10 ** (-20 / 20), dtype=complex)  # a -20 dBFS carrier at 0 Hz
    expected = -50.0 + 10 * math.log10(BW_HZ / FS_HZ)
    assert measure(floor + lo_leak) == pytest.approx(expected, abs=0.2)


def test_clipping_is_flagged() -> None:
    settings = MeasureSettings(bandwidth_hz=BW_HZ)
    clean = settings.measure(tone(-6.0, 10e3), FS_HZ)
    hot = settings.measure(np.clip((tone(3.0, 10e3)).real, -1, 1)
                           + 1j * np.clip(tone(3.0, 10e3).imag, -1, 1), FS_HZ)
    assert not clean.clipped
    assert hot.clipped
    assert hot.clipped_fraction > 0.1
    assert clipped_fraction(np.array([0.5 + 0.5j, 1.0 + 0j])) == 0.5


def test_calibration_offset_by_gain_interpolates() -> None:
    cal = Calibration(offsets_db={0.0: -10.0, 20.0: -30.0})
    assert cal.offset_db(10.0) == pytest.approx(-20.0)
    assert cal.offset_db(40.0) == pytest.approx(-30.0)
    settings = MeasureSettings(bandwidth_hz=BW_HZ, calibration=cal)
    reading = settings.measure(tone(-30.0, 20e3), FS_HZ, gain_db=10.0)
    assert reading.rssi_dbm == pytest.approx(reading.power_dbfs - 20.0)


def test_settings_from_options_name_the_bad_field() -> None:
    with pytest.raises(ConfigError, match="bandwidth_hz"):
        MeasureSettings.from_options({})
    with pytest.raises(ConfigError, match="calibration_db"):
        MeasureSettings.from_options({"bandwidth_hz": 1e5, "calibration_db": "x"})
    settings = MeasureSettings.from_options({"bandwidth_hz": 1e5, "calibration_db": {10: -60}})
    assert settings.calibration.offset_db(10) == -60
    assert settings.iq_samples(2, 0.0, FS_HZ) == 2 * 16 * 1024
    assert settings.iq_samples(1, 1.0, FS_HZ) == 1000 * 1024
