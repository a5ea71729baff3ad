"""Channel power from complex IQ: the measurement core shared by the SDR drivers.

The band power is a Welch-style estimate. Each block of ``fft_size`` samples x_n is windowed
(Hann, w_n) and transformed; with S2 = sum w_n^2, |X_k|^2 / (N S2) is the power in bin k, so the
bins of white noise of power P sum to P B / fs over a band B, and a tone of amplitude A sums to
A^2 wherever its main lobe falls inside the band (Parseval). The bins within +-B/2 of the
channel centre are summed and averaged over every complete block. The DC bins (the direct-
conversion LO leak) are excluded: they are replaced by the mean of the bins either side, so a
flat spectrum keeps its power.

Power is in dBFS: 0 dBFS is a full-scale complex sine, mean |x|^2 = 1 with I and Q scaled to
[-1, 1]. ``rssi_dbm = power_dbfs + calibration_db``, where the calibration offset belongs to the
receiver's gain setting (:class:`Calibration`). A block whose I or Q reaches ``CLIP_LEVEL`` of
full scale counts as clipped.
"""

from __future__ import annotations

import asyncio
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
import numpy.typing as npt
from scipy.special import gammaincinv

from companion.errors import ConfigError
from companion.radio.driver import RadioReading

CLIP_LEVEL = 0.995
"""|I| or |Q| at or above this fraction of full scale counts as clipped (8-bit: codes 0, 255)."""

ComplexArray = npt.NDArray[np.complex64]

@dataclass(frozen=True, kw_only=True)
class Calibration:
    """dBFS -> dBm offsets (dB) by receiver gain (dB), linearly interpolated, held at the ends.

    One entry is a fixed offset. ``offsets_db[gain_db]`` is what a reference source of known
    dBm at the antenna port measures: ``dBm - dBFS``.
    """

    offsets_db: Mapping[float, float] = field(default_factory=lambda: {0.0: 0.0})

    def offset_db(self, gain_db: float | None) -> float:
        """The offset (dB) at ``gain_db``; automatic gain (None) uses the lowest gain's entry."""
        gains = sorted(self.offsets_db)
        if gain_db is None:
            return float(self.offsets_db[gains[0]])
        return float(np.interp(gain_db, gains, [self.offsets_db[g] for g in gains]))

    @staticmethod
    def from_option(value: Any, name: str = "radio.options.calibration_db") -> Calibration:
        """From a number (one offset, dB) or a mapping gain_db -> offset_db."""
        if isinstance(value, int | float) and not isinstance(value, bool):
            return Calibration(offsets_db={0.0: float(value)})
        if isinstance(value, Mapping) and value:
            try:
                return Calibration(offsets_db={float(g): float(o) for g, o in value.items()})
            except (TypeError, ValueError):
                pass
        raise ConfigError(name, "must be an offset in dB or a mapping gain_db -> offset_db")


@dataclass(frozen=True, kw_only=True)
class BandPower:
    """One channel-power measurement: ``power_dbfs`` over the band, ``rssi_dbm`` after the
    calibration offset, the IQ sample count and the clipped fraction of samples."""

    power_dbfs: float
    rssi_dbm: float
    iq_samples: int
    blocks: int
    clipped_fraction: float

    @property
    def clipped(self) -> bool:
        """Some sample reached full scale: the power is a lower bound."""
        return self.clipped_fraction > 0.0

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready fields (``companion radio measure``)."""
        return {"power_dbfs": self.power_dbfs, "rssi_dbm": self.rssi_dbm,
                "iq_samples": self.iq_samples, "blocks": self.blocks,
                "clipped": self.clipped, "clipped_fraction": self.clipped_fraction}


def clipped_fraction(iq: npt.ArrayLike, full_scale: float = 1.0) -> float:
    """Fraction of samples whose I or Q is at or beyond ``CLIP_LEVEL`` of ``full_scale``."""
    x = np.asarray(iq)
    if x.size == 0:
        return 0.0
    limit = CLIP_LEVEL * full_scale
    return float(np.mean((np.abs(x.real) >= limit) | (np.abs(x.imag) >= limit)))


def bin_powers(iq: npt.ArrayLike, *, sample_rate_hz: float, fft_size: int = 1024,
               dc_bins: int = 1) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """The averaged spectrum: each bin's frequency (Hz from baseband centre, FFT order) and its
    power |X_k|^2 / (N S2) (full-scale units) averaged over every complete block of
    ``fft_size``, the bins within ``dc_bins`` of 0 Hz replaced by their neighbours' mean."""
    x = np.asarray(iq, dtype=np.complex128)
    blocks = x.size // fft_size
    if blocks == 0:
        raise ValueError(f"need at least fft_size={fft_size} samples, got {x.size}")
    window = np.hanning(fft_size)
    spectra = np.fft.fft(x[: blocks * fft_size].reshape(blocks, fft_size) * window, axis=1)
    bin_power = np.mean(np.abs(spectra) ** 2, axis=0) / (fft_size * np.sum(window**2))
    if dc_bins > 0:  # the LO leak: bins -dc_bins..dc_bins take the mean of the next bin out
        bin_power[_dc(fft_size, dc_bins)] = bin_power[[dc_bins + 1, -dc_bins - 1]].mean()
    return np.fft.fftfreq(fft_size, d=1.0 / sample_rate_hz).astype(np.float64), bin_power


def _dc(fft_size: int, dc_bins: int) -> npt.NDArray[np.intp]:
    """The indices of the bins within ``dc_bins`` of 0 Hz (FFT order)."""
    return np.r_[0 : dc_bins + 1, fft_size - dc_bins : fft_size]


def _in_band(freqs_hz: npt.NDArray[np.float64], sample_rate_hz: float, bandwidth_hz: float,
             offset_hz: float) -> npt.NDArray[np.bool_]:
    if not (bandwidth_hz > 0 and abs(offset_hz) + bandwidth_hz / 2 <= sample_rate_hz / 2):
        raise ValueError("the band must lie inside +-sample_rate_hz / 2")
    return np.abs(freqs_hz - offset_hz) <= bandwidth_hz / 2


def band_power_dbfs(iq: npt.ArrayLike, *, sample_rate_hz: float, bandwidth_hz: float,
                    offset_hz: float = 0.0, fft_size: int = 1024, dc_bins: int = 1) -> float:
    """Mean power (dBFS) in ``bandwidth_hz`` around ``offset_hz`` from baseband centre.

    Parameters
    ----------
    iq : (n,) complex, I and Q in [-1, 1]; only complete blocks of ``fft_size`` are used.
    sample_rate_hz, bandwidth_hz, offset_hz : the band, Hz (it must fit inside +-fs/2).
    dc_bins : bins either side of 0 Hz (and 0 Hz itself) replaced by their neighbours' mean;
        0 keeps DC.

    Returns -inf for a band with no power.
    """
    freqs_hz, bin_power = bin_powers(iq, sample_rate_hz=sample_rate_hz, fft_size=fft_size,
                                     dc_bins=dc_bins)
    power = float(np.sum(bin_power[_in_band(freqs_hz, sample_rate_hz, bandwidth_hz,
                                            offset_hz)]))
    return 10.0 * math.log10(power) if power > 0 else -math.inf


MIN_NOISE_BINS = 16
"""Out-of-band bins needed for a noise estimate (fewer: no band-to-noise ratio)."""


def band_to_noise_db(iq: npt.ArrayLike, *, sample_rate_hz: float, bandwidth_hz: float,
                     offset_hz: float = 0.0, fft_size: int = 1024,
                     dc_bins: int = 1) -> float | None:
    """In-band power over the noise expected in the band, dB: (S + N) / N, 0 dB for noise
    alone. The noise is estimated out of band, so the band must leave room beside it.

    The noise power per bin is the median of the out-of-band bins (the DC bins, copies of
    their neighbours, left out), which an emitter or a leaking tone out of band barely moves.
    A bin of white noise averaged over K blocks is Gamma(K)-distributed, whose median is
    ``gammaincinv(K, 0.5) / K`` of its mean; dividing by that makes the estimate unbiased. The
    noise in the band is then that mean times the number of in-band bins.

    Returns None when fewer than ``MIN_NOISE_BINS`` bins lie out of band, or when they hold no
    power (a noiseless signal).
    """
    x = np.asarray(iq)
    freqs_hz, bin_power = bin_powers(x, sample_rate_hz=sample_rate_hz, fft_size=fft_size,
                                     dc_bins=dc_bins)
    in_band = _in_band(freqs_hz, sample_rate_hz, bandwidth_hz, offset_hz)
    noise_bins = ~in_band
    if dc_bins > 0:
        noise_bins[_dc(fft_size, dc_bins)] = False
    if np.count_nonzero(noise_bins) < MIN_NOISE_BINS:
        return None
    blocks = x.size // fft_size
    noise_per_bin = float(np.median(bin_power[noise_bins])) / (gammaincinv(blocks, 0.5) / blocks)
    if noise_per_bin <= 0:
        return None
    return 10.0 * math.log10(float(np.sum(bin_power[in_band])) /
                             (noise_per_bin * np.count_nonzero(in_band)))


@dataclass(frozen=True, kw_only=True)
class MeasureSettings:
    """How a reading's IQ becomes a power: the band (Hz) about the tuned centre, the FFT size,
    the blocks averaged per sample of a reading, and the dBFS -> dBm calibration."""

    bandwidth_hz: float
    offset_hz: float = 0.0
    fft_size: int = 1024
    blocks: int = 16
    calibration: Calibration = field(default_factory=Calibration)

    OPTIONS = ("bandwidth_hz", "offset_hz", "fft_size", "blocks", "calibration_db")

    @staticmethod
    def from_options(options: Mapping[str, Any]) -> MeasureSettings:
        """From the radio.options keys in ``OPTIONS``; ``bandwidth_hz`` is required."""
        if "bandwidth_hz" not in options:
            raise ConfigError("radio.options.bandwidth_hz",
                              "required: the channel bandwidth to measure, Hz")
        bandwidth = _number(options, "bandwidth_hz", None, positive=True)
        fft_size = int(_number(options, "fft_size", 1024, positive=True))
        blocks = int(_number(options, "blocks", 16, positive=True))
        return MeasureSettings(bandwidth_hz=bandwidth,
                               offset_hz=_number(options, "offset_hz", 0.0),
                               fft_size=fft_size, blocks=blocks,
                               calibration=Calibration.from_option(
                                   options.get("calibration_db", 0.0)))

    def check_band(self, sample_rate_hz: float) -> None:
        """ConfigError unless the band lies inside +-``sample_rate_hz`` / 2 (checked before a
        flight, not at every reading)."""
        if abs(self.offset_hz) + self.bandwidth_hz / 2 > sample_rate_hz / 2:
            raise ConfigError("radio.options.bandwidth_hz",
                              f"the band {self.offset_hz:+g} Hz +- {self.bandwidth_hz / 2:g} Hz "
                              f"does not fit in the sample rate {sample_rate_hz:g} Hz")

    def iq_samples(self, samples: int, dwell_s: float, sample_rate_hz: float) -> int:
        """IQ samples for one reading: ``samples`` x ``blocks`` FFT blocks, or ``dwell_s`` of
        signal if that is longer, in whole blocks."""
        blocks = max(samples * self.blocks, math.ceil(dwell_s * sample_rate_hz / self.fft_size))
        return blocks * self.fft_size

    def measure(self, iq: npt.ArrayLike, sample_rate_hz: float,
                gain_db: float | None = None) -> BandPower:
        """The band power of ``iq`` (I, Q in [-1, 1]) with the offset for ``gain_db``."""
        x = np.asarray(iq)
        power_dbfs = band_power_dbfs(x, sample_rate_hz=sample_rate_hz,
                                     bandwidth_hz=self.bandwidth_hz, offset_hz=self.offset_hz,
                                     fft_size=self.fft_size)
        return BandPower(power_dbfs=power_dbfs,
                         rssi_dbm=power_dbfs + self.calibration.offset_db(gain_db),
                         iq_samples=int(x.size), blocks=int(x.size // self.fft_size),
                         clipped_fraction=clipped_fraction(x))


def _number(options: Mapping[str, Any], key: str, default: float | None,
            positive: bool = False) -> float:
    value = options.get(key, default)
    if not isinstance(value, int | float) or isinstance(value, bool) or (positive and value <= 0):
        raise ConfigError(f"radio.options.{key}", "must be a number" + (" > 0" if positive else ""))
    return float(value)


class IqSource(Protocol):
    """A blocking IQ receiver: ``read_iq(n)`` returns n complex samples, I and Q in [-1, 1]."""

    sample_rate_hz: float
    center_hz: float
    gain_db: float | None

    def read_iq(self, n: int) -> ComplexArray: ...

    def close(self) -> None: ...


@dataclass(frozen=True, kw_only=True)
class IqCapture:
    """A reading with the IQ it was measured from and the receiver's tuning (for the recorder):
    sample rate and centre in Hz, gain in dB (None: automatic or unknown)."""

    iq: ComplexArray
    power: BandPower
    reading: RadioReading
    sample_rate_hz: float
    center_hz: float
    gain_db: float | None


class IqRadio:
    """A RadioDriver over an :class:`IqSource`: blocking reads run in a worker thread
    (``asyncio.to_thread``) so the flight loop keeps running; the position is ignored."""

    knows_truth = False

    def __init__(self, source: IqSource, settings: MeasureSettings) -> None:
        self.source = source
        self.settings = settings

    async def capture(self, position_enu_m: tuple[float, float, float], samples: int,
                      dwell_s: float) -> IqCapture:
        """Read one reading's IQ and measure it."""
        n = self.settings.iq_samples(samples, dwell_s, self.source.sample_rate_hz)
        iq = await asyncio.to_thread(self.source.read_iq, n)
        power = self.settings.measure(iq, self.source.sample_rate_hz, self.source.gain_db)
        reading = RadioReading(rssi_dbm=power.rssi_dbm, samples=samples, saturated=power.clipped)
        return IqCapture(iq=iq, power=power, reading=reading,
                         sample_rate_hz=self.source.sample_rate_hz,
                         center_hz=self.source.center_hz, gain_db=self.source.gain_db)

    async def read(self, position_enu_m: tuple[float, float, float], samples: int,
                   dwell_s: float) -> RadioReading:
        """One reading: channel power (dBm) over ``samples`` x ``blocks`` FFT blocks."""
        return (await self.capture(position_enu_m, samples, dwell_s)).reading

    async def close(self) -> None:
        """Release the receiver (in a worker thread: closing a device may block)."""
        await asyncio.to_thread(self.source.close)


def check_options(options: Mapping[str, Any], driver: str, known: tuple[str, ...]) -> None:
    """ConfigError naming the first option ``driver`` does not know."""
    unknown = sorted(set(options) - set(known) - set(MeasureSettings.OPTIONS))
    if unknown:
        raise ConfigError(f"radio.options.{unknown[0]}",
                          f"unknown option of the {driver} driver (known: "
                          f"{', '.join(sorted({*known, *MeasureSettings.OPTIONS}))})")


def missing_package(package: str, module: str, driver: str, error: Exception) -> ConfigError:
    """The ConfigError for an optional library that did not import, naming the package."""
    return ConfigError("radio.driver", f"the {driver} driver needs the {package} package "
                                       f"(import {module} failed: {error})")
