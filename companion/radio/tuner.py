"""What a tuned receiver (``rtlsdr``, ``soapy``) is set to, and its ``radio.options`` read once
for both drivers: the tuner settings and the IQ measurement settings."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from companion.errors import ConfigError
from companion.radio.iq_power import MeasureSettings, check_options

DEFAULT_SAMPLE_RATE_HZ = 1.024e6


@dataclass(frozen=True, kw_only=True)
class TunerSettings:
    """What the receiver is tuned to: centre and sample rate (Hz), gain (dB, None = automatic)
    and the crystal correction (ppm)."""

    center_hz: float
    sample_rate_hz: float = DEFAULT_SAMPLE_RATE_HZ
    gain_db: float | None = None
    ppm: int = 0

    @staticmethod
    def from_options(options: dict[str, Any]) -> TunerSettings:
        """From radio.options; ConfigError naming the field when one is missing or wrong."""
        center = options.get("center_hz")
        if not isinstance(center, int | float) or center <= 0:
            raise ConfigError("radio.options.center_hz", "required: the tuned centre, Hz (> 0)")
        rate = options.get("sample_rate_hz", DEFAULT_SAMPLE_RATE_HZ)
        if not isinstance(rate, int | float) or rate <= 0:
            raise ConfigError("radio.options.sample_rate_hz", "must be a number > 0 (Hz)")
        gain = options.get("gain_db", "auto")
        if gain != "auto" and not isinstance(gain, int | float):
            raise ConfigError("radio.options.gain_db", "must be a number (dB) or 'auto'")
        ppm = options.get("ppm", 0)
        if not isinstance(ppm, int):
            raise ConfigError("radio.options.ppm", "must be an integer (ppm)")
        return TunerSettings(center_hz=float(center), sample_rate_hz=float(rate),
                             gain_db=None if gain == "auto" else float(gain), ppm=ppm)


def tuned_options(options: dict[str, Any], driver: str,
                  known: tuple[str, ...]) -> tuple[MeasureSettings, TunerSettings]:
    """The measurement and tuner settings in ``driver``'s radio.options (``known``: its own
    option names), the measured channel checked to fit the sample rate; ConfigError naming the
    first option unknown or wrong."""
    check_options(options, driver, known)
    settings = MeasureSettings.from_options(options)
    tuner = TunerSettings.from_options(options)
    settings.check_band(tuner.sample_rate_hz)
    return settings, tuner
