"""The ``soapy`` driver: any receiver SoapySDR supports, through its Python bindings.

Options: ``device`` (a SoapySDR device string, e.g. ``driver=rtlsdr`` or
``driver=uhd,serial=...``; default: the first device found), ``channel`` (default 0),
``center_hz`` (required, Hz), ``sample_rate_hz`` (default 1.024 MHz), ``gain_db`` (a number
or "auto"), ``antenna``, and the measurement options of
:class:`~companion.radio.iq_power.MeasureSettings`.

The bindings (module ``SoapySDR``) are not on PyPI: Debian ships them as ``python3-soapysdr``
for the system Python, in ``/usr/lib/python3/dist-packages``. They load into another Python of
the same version when that directory's ``SoapySDR.py`` and ``_SoapySDR*.so`` are on its path
(``.ci/run`` links them so); :func:`status` says which case holds here.
"""

from __future__ import annotations

import logging
import sysconfig
from pathlib import Path
from typing import Any

import numpy as np

from companion.errors import ConfigError, ReceiverError
from companion.radio.driver import RadioContext
from companion.radio.iq_power import ComplexArray, IqRadio, missing_package
from companion.radio.native_stderr import native_stderr_logged
from companion.radio.tuner import TunerSettings, tuned_options

log = logging.getLogger(__name__)

DEBIAN_DIST_PACKAGES = Path("/usr/lib/python3/dist-packages")
READ_TIMEOUT_US = 1_000_000
OPTIONS = ("device", "channel", "center_hz", "sample_rate_hz", "gain_db", "antenna")
PACKAGE = "SoapySDR Python bindings (Debian: apt-get install python3-soapysdr)"


def _import() -> Any:
    try:
        import SoapySDR
    except ImportError as e:
        raise missing_package(PACKAGE, "SoapySDR", "soapy", e) from e
    return SoapySDR


class SoapySource:
    """An IqSource on a SoapySDR device, streaming complex float32 from one channel."""

    def __init__(self, device: str, channel: int, tuner: TunerSettings,
                 antenna: str | None = None) -> None:
        self._soapy = _import()
        self._channel = channel
        try:
            with native_stderr_logged(log, "SoapySDR"):  # its modules' chatter
                self._open(device, channel, tuner, antenna)
        except (RuntimeError, ValueError) as e:  # what the SWIG bindings raise
            raise ReceiverError(f"SoapySDR device {device!r}: {e}") from e
        self.center_hz, self.sample_rate_hz, self.gain_db = (tuner.center_hz,
                                                             tuner.sample_rate_hz, tuner.gain_db)
        log.info("SoapySDR %s: %s", device or "(first device)", self._device.getHardwareKey())

    def _open(self, device: str, channel: int, tuner: TunerSettings,
              antenna: str | None) -> None:
        """Open ``device``, tune ``channel`` and start its stream."""
        soapy, rx = self._soapy, self._soapy.SOAPY_SDR_RX
        self._device = soapy.Device(device)
        if antenna is not None:
            self._device.setAntenna(rx, channel, antenna)
        self._device.setSampleRate(rx, channel, tuner.sample_rate_hz)
        self._device.setFrequency(rx, channel, tuner.center_hz)
        automatic = tuner.gain_db is None
        if self._device.hasGainMode(rx, channel):
            self._device.setGainMode(rx, channel, automatic)
        if not automatic:
            self._device.setGain(rx, channel, tuner.gain_db)
        self._stream = self._device.setupStream(rx, soapy.SOAPY_SDR_CF32, [channel])
        self._device.activateStream(self._stream)

    def read_iq(self, n: int) -> ComplexArray:
        """``n`` complex samples; ReceiverError with SoapySDR's reason when a read fails."""
        out = np.empty(n, dtype=np.complex64)
        filled = 0
        while filled < n:
            result = self._device.readStream(self._stream, [out[filled:]], n - filled,
                                             timeoutUs=READ_TIMEOUT_US)
            if result.ret < 0:
                raise ReceiverError(f"SoapySDR readStream: {self._soapy.errToStr(result.ret)} "
                                    f"({result.ret}) after {filled} of {n} samples")
            filled += result.ret
        return out

    def close(self) -> None:
        """Stop the stream and release the device."""
        self._device.deactivateStream(self._stream)
        self._device.closeStream(self._stream)


def from_options(options: dict[str, Any], context: RadioContext) -> IqRadio:
    """Factory for the registry (see the module docstring for the options)."""
    settings, tuner = tuned_options(options, "soapy", OPTIONS)
    channel = options.get("channel", 0)
    if not isinstance(channel, int) or channel < 0:
        raise ConfigError("radio.options.channel", "must be an integer >= 0")
    antenna = options.get("antenna")
    source = SoapySource(str(options.get("device", "")), channel, tuner,
                         None if antenna is None else str(antenna))
    return IqRadio(source, settings)


def status() -> tuple[bool, str]:
    """Whether the bindings import here, and why not."""
    try:
        soapy = _import()
    except ConfigError as e:
        debian = DEBIAN_DIST_PACKAGES / f"_SoapySDR{sysconfig.get_config_var('EXT_SUFFIX')}"
        if debian.exists():
            return False, (f"{e.problem}; Debian's build for this Python version is in "
                           f"{DEBIAN_DIST_PACKAGES}: put SoapySDR.py and {debian.name} on the "
                           "path (.ci/run does)")
        return False, e.problem
    return True, f"SoapySDR {soapy.getAPIVersion()} (lib {soapy.getLibVersion()})"
