"""The ``zmq`` driver: readings from a GNU Radio flowgraph through its ZMQ PUB Sink.

What the sink sends is read by :mod:`~companion.radio.gnuradio_zmq.wire` and its socket
drained by :mod:`~companion.radio.gnuradio_zmq.subscriber`; this module holds the two drivers
over them and their options.

Options (mission ``radio.options``): ``address`` (required: the sink's address as this
machine reaches it, e.g. ``tcp://127.0.0.1:5555``), ``format`` (required: ``complex64`` for
raw IQ, a sink of type complex; ``float32`` for a power stream, a sink of type float, one value
per item), ``pass_tags`` and ``key`` as set on the sink (false, ""), ``timeout_s`` (default
2 s: the longest silence a reading waits through before a ReceiverError) and
``calibration_db`` (a number: dB added to the measured power). ``complex64`` needs
``sample_rate_hz`` (the stream's rate at the sink, Hz) and takes the measurement options of
:class:`~companion.radio.iq_power.MeasureSettings` (``bandwidth_hz`` required) and
``center_hz`` (the flowgraph's tuned centre, Hz, for IQ recordings only). ``float32`` needs
``scale``: ``db`` (each item is a power in dB) or ``linear`` (a power in linear units).

A reading is over the items that arrive after ``read`` is called: ``complex64``, the first
``samples`` x ``blocks`` FFT blocks of them (or ``dwell_s`` of signal at ``sample_rate_hz`` if
longer); ``float32``, every item arriving within ``dwell_s`` of the call, and at least the first
``samples``.
"""

from __future__ import annotations

import asyncio
import logging
import math
import re
from typing import Any

import numpy as np
import numpy.typing as npt

from companion.errors import ConfigError
from companion.radio.driver import RadioContext, RadioReading
from companion.radio.gnuradio_zmq.subscriber import Subscriber, import_zmq
from companion.radio.iq_power import IqCapture, MeasureSettings, band_to_noise_db

log = logging.getLogger(__name__)

DEFAULT_TIMEOUT_S = 2.0
ADDRESS = re.compile(r"^(tcp|ipc|inproc)://.+")
FORMATS = {"complex64": np.dtype("<c8"), "float32": np.dtype("<f4")}
SCALES = ("db", "linear")
COMMON = ("address", "format", "pass_tags", "key", "timeout_s", "calibration_db")
OWN = {"complex64": (*COMMON, "sample_rate_hz", "center_hz", *MeasureSettings.OPTIONS),
       "float32": (*COMMON, "scale")}


class ZmqIqRadio:
    """A RadioDriver over a ``complex64`` sink: the band power of the IQ core over the first
    ``samples`` x ``blocks`` FFT blocks (or ``dwell_s`` of signal) arriving after the call, and
    as quality the band-to-noise ratio (dB, :func:`~companion.radio.iq_power.band_to_noise_db`).
    The position is ignored."""

    knows_truth = False

    def __init__(self, subscriber: Subscriber, settings: MeasureSettings, *,
                 sample_rate_hz: float, center_hz: float) -> None:
        self.subscriber = subscriber
        self.settings = settings
        self.sample_rate_hz, self.center_hz = sample_rate_hz, center_hz
        self.span_mono_s: tuple[float, float] | None = None
        """Arrival (monotonic seconds) of the first and the last message of the last reading."""

    def _measure(self, iq: npt.NDArray[np.complex64], samples: int) -> IqCapture:
        power = self.settings.measure(iq, self.sample_rate_hz)
        quality = band_to_noise_db(iq, sample_rate_hz=self.sample_rate_hz,
                                   bandwidth_hz=self.settings.bandwidth_hz,
                                   offset_hz=self.settings.offset_hz,
                                   fft_size=self.settings.fft_size)
        reading = RadioReading(rssi_dbm=power.rssi_dbm, samples=samples,
                               saturated=power.clipped, quality=quality)
        return IqCapture(iq=iq, power=power, reading=reading, sample_rate_hz=self.sample_rate_hz,
                         center_hz=self.center_hz, gain_db=None)

    async def capture(self, position_enu_m: tuple[float, float, float], samples: int,
                      dwell_s: float) -> IqCapture:
        """One reading with its IQ (measured in a worker thread)."""
        n = self.settings.iq_samples(samples, dwell_s, self.sample_rate_hz)
        collection = await self.subscriber.collect(n, 0.0)
        self.span_mono_s = (collection.first_s, collection.last_s)
        return await asyncio.to_thread(self._measure, collection.values()[:n], samples)

    async def read(self, position_enu_m: tuple[float, float, float], samples: int,
                   dwell_s: float) -> RadioReading:
        """One reading: band power (dBm after ``calibration_db``) and its quality."""
        return (await self.capture(position_enu_m, samples, dwell_s)).reading

    async def close(self) -> None:
        """Stop the receiver thread and close the socket."""
        await asyncio.to_thread(self.subscriber.close)


class ZmqPowerRadio:
    """A RadioDriver over a ``float32`` power sink: the mean power (averaged in linear units)
    of every item arriving within ``dwell_s`` of the call, at least ``samples`` of them, plus
    ``calibration_db``. ``RadioReading.samples`` is the number of items averaged; no quality.
    The position is ignored."""

    knows_truth = False

    def __init__(self, subscriber: Subscriber, *, scale: str, calibration_db: float) -> None:
        self.subscriber = subscriber
        self.scale, self.calibration_db = scale, calibration_db
        self.span_mono_s: tuple[float, float] | None = None
        """Arrival (monotonic seconds) of the first and the last message of the last reading."""

    async def read(self, position_enu_m: tuple[float, float, float], samples: int,
                   dwell_s: float) -> RadioReading:
        """One reading (dBm after ``calibration_db``; NaN when the mean power is not > 0)."""
        collection = await self.subscriber.collect(samples, dwell_s)
        self.span_mono_s = (collection.first_s, collection.last_s)
        values = collection.values().astype(np.float64)
        mean = float(np.mean(10.0 ** (values / 10.0) if self.scale == "db" else values))
        power_db = 10.0 * math.log10(mean) if mean > 0 else math.nan
        return RadioReading(rssi_dbm=power_db + self.calibration_db, samples=int(values.size))

    async def close(self) -> None:
        """Stop the receiver thread and close the socket."""
        await asyncio.to_thread(self.subscriber.close)


def _number(options: dict[str, Any], key: str, default: float | None, what: str,
            minimum: float | None = 0.0) -> float:
    """The option ``key`` as a number (> ``minimum`` when given); ConfigError naming it."""
    value = options.get(key, default)
    if (not isinstance(value, int | float) or isinstance(value, bool)
            or (minimum is not None and value <= minimum)):
        raise ConfigError(f"radio.options.{key}", what)
    return float(value)


def from_options(options: dict[str, Any], context: RadioContext) -> ZmqIqRadio | ZmqPowerRadio:
    """Factory for the registry (see the module docstring for the options)."""
    fmt = options.get("format")
    every = (*OWN["complex64"], *OWN["float32"])
    known = OWN.get(fmt, every) if isinstance(fmt, str) else every
    unknown = sorted(set(options) - set(known))
    if unknown:
        raise ConfigError(f"radio.options.{unknown[0]}",
                          f"unknown option of the zmq driver (known"
                          f"{f' with format {fmt}' if fmt in OWN else ''}: "
                          f"{', '.join(sorted(set(known)))})")
    if fmt not in OWN:
        raise ConfigError("radio.options.format", "required: complex64 (raw IQ, a complex "
                                                  "sink) or float32 (a power stream, a float "
                                                  "sink)")
    address = options.get("address")
    if not isinstance(address, str) or not ADDRESS.match(address):
        raise ConfigError("radio.options.address", "required: the PUB sink's address as this "
                                                   "machine reaches it, e.g. "
                                                   "tcp://127.0.0.1:5555")
    pass_tags, key = options.get("pass_tags", False), options.get("key", "")
    if not isinstance(pass_tags, bool):
        raise ConfigError("radio.options.pass_tags", "must be true or false, as on the sink")
    if not isinstance(key, str):
        raise ConfigError("radio.options.key", "must be a string, the sink's key")
    timeout_s = _number(options, "timeout_s", DEFAULT_TIMEOUT_S, "must be a number > 0 (s)")
    calibration_db = _number(options, "calibration_db", 0.0, "must be a number (dB): the "
                             "zmq driver does not know the flowgraph's gain", minimum=None)
    radio: ZmqIqRadio | ZmqPowerRadio
    if fmt == "complex64":
        if "sample_rate_hz" not in options:
            raise ConfigError("radio.options.sample_rate_hz", "required with format complex64: "
                                                              "the stream's rate at the sink, Hz")
        rate_hz = _number(options, "sample_rate_hz", None, "must be a number > 0 (Hz)")
        center_hz = _number(options, "center_hz", 0.0, "must be a number >= 0 (Hz)",
                            minimum=None)
        if center_hz < 0:
            raise ConfigError("radio.options.center_hz", "must be a number >= 0 (Hz)")
        settings = MeasureSettings.from_options(options)
        settings.check_band(rate_hz)
        subscriber = Subscriber(address=address, dtype=FORMATS[fmt], pass_tags=pass_tags,
                                key=key, timeout_s=timeout_s)
        radio = ZmqIqRadio(subscriber, settings, sample_rate_hz=rate_hz, center_hz=center_hz)
    else:
        scale = options.get("scale")
        if scale not in SCALES:
            raise ConfigError("radio.options.scale", "required with format float32: db (each "
                                                     "item a power in dB) or linear")
        subscriber = Subscriber(address=address, dtype=FORMATS[fmt], pass_tags=pass_tags,
                                key=key, timeout_s=timeout_s)
        radio = ZmqPowerRadio(subscriber, scale=scale, calibration_db=calibration_db)
    log.info("zmq %s: %s%s%s", address, fmt, ", tags" if pass_tags else "",
             f", key {key!r}" if key else "")
    return radio


def status() -> tuple[bool, str]:
    """Whether pyzmq imports here, and its version."""
    try:
        zmq = import_zmq()
    except ConfigError as e:
        return False, e.problem
    return True, (f"pyzmq {zmq.__version__} (libzmq {zmq.zmq_version()}): a GNU Radio ZMQ "
                  "PUB sink")
