"""The ``zmq`` driver: readings from a GNU Radio flowgraph through its ZMQ PUB Sink.

What the sink sends (gr-zeromq 3.10, ``base_sink_impl::send_message``): one ZMQ message per
call of its work function, carrying that call's items as the raw bytes of the flowgraph's
buffer (host order: little-endian on every platform GNU Radio ships for). With a ``key`` set,
each message is two frames, the key then the data. With ``pass_tags`` on, the data frame starts
with a tag header (``tag_headers.cc``): magic 0x5FF0 (uint16), version 1 (uint8), the absolute
offset of the first item and the number of tags (uint64 each, host order), then per tag its
offset (uint64) and three PMTs (key, value, srcid) in PMT serialization (big-endian, type byte
first, ``pmt_serialize.cc``); the items follow. The header is skipped; the tags are not used.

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

A background thread keeps the socket drained and stamps each message on arrival
(``time.monotonic()``), so what a reading sees is what the flowgraph is publishing now, not a
queue of old messages. A reading is over the items that arrive after ``read`` is called:
``complex64``, the first ``samples`` x ``blocks`` FFT blocks of them (or ``dwell_s`` of signal
at ``sample_rate_hz`` if longer); ``float32``, every item arriving within ``dwell_s`` of the
call, and at least the first ``samples``.
"""

from __future__ import annotations

import asyncio
import logging
import math
import re
import struct
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

from companion.errors import ConfigError, ReceiverError
from companion.radio.driver import RadioContext, RadioReading
from companion.radio.iq_power import (
    IqCapture,
    MeasureSettings,
    band_to_noise_db,
    missing_package,
)

if TYPE_CHECKING:
    import zmq

log = logging.getLogger(__name__)

PACKAGE = "pyzmq (a dependency of sssl-companion: pip install pyzmq)"
POLL_S = 0.05
"""How often the receiver thread wakes without a message (seconds): the silence check and
``close`` wait at most this long."""
DEFAULT_TIMEOUT_S = 2.0
ADDRESS = re.compile(r"^(tcp|ipc|inproc)://.+")
FORMATS = {"complex64": np.dtype("<c8"), "float32": np.dtype("<f4")}
SCALES = ("db", "linear")
COMMON = ("address", "format", "pass_tags", "key", "timeout_s", "calibration_db")
OWN = {"complex64": (*COMMON, "sample_rate_hz", "center_hz", *MeasureSettings.OPTIONS),
       "float32": (*COMMON, "scale")}

TAG_HEADER = struct.Struct("<HBQQ")
"""magic, version, offset of the first item, tag count."""
TAG_MAGIC, TAG_VERSION = 0x5FF0, 1
TAG_OFFSET = struct.Struct("<Q")
_U16, _U32 = struct.Struct(">H"), struct.Struct(">I")
PMT_FIXED = {0x00: 0, 0x01: 0, 0x06: 0, 0x03: 4, 0x04: 8, 0x05: 16, 0x0B: 8, 0x0D: 8}
"""PMT types of a fixed payload size (bytes): true, false, null, int32, double, complex,
uint64, int64."""
PMT_SYMBOL, PMT_PAIR, PMT_DICT, PMT_VECTOR, PMT_UNIFORM, PMT_TUPLE = 2, 7, 9, 8, 10, 12
UNIFORM_ITEM_BYTES = (1, 1, 2, 2, 4, 4, 8, 8, 4, 8, 8, 16)
"""Element size (bytes) of a uniform vector by subtype: u8 s8 u16 s16 u32 s32 u64 s64 f32 f64
c32 c64."""


def _import() -> Any:
    try:
        import zmq
    except ImportError as e:
        raise missing_package(PACKAGE, "zmq", "zmq", e) from e
    return zmq


class WireError(ValueError):
    """A message that is not what the configured sink sends."""


def _pmt_end(data: memoryview, pos: int) -> int:
    """The offset just past the serialized PMT starting at ``pos``."""
    kind = data[pos]
    pos += 1
    if kind in PMT_FIXED:
        return pos + PMT_FIXED[kind]
    if kind == PMT_SYMBOL:
        return pos + 2 + _U16.unpack_from(data, pos)[0]
    if kind in (PMT_PAIR, PMT_DICT):
        return _pmt_end(data, _pmt_end(data, pos))
    if kind in (PMT_VECTOR, PMT_TUPLE):
        count = _U32.unpack_from(data, pos)[0]
        pos += 4
        for _ in range(count):
            pos = _pmt_end(data, pos)
        return pos
    if kind == PMT_UNIFORM:
        subtype = data[pos] & 0x7F  # the high bit is an endianness flag, never set
        count, pad = _U32.unpack_from(data, pos + 1)[0], data[pos + 5]
        if subtype >= len(UNIFORM_ITEM_BYTES):
            raise WireError(f"unknown PMT uniform vector type {subtype}")
        return pos + 6 + pad + count * UNIFORM_ITEM_BYTES[subtype]
    raise WireError(f"unknown PMT type {kind:#04x}")


def skip_tag_header(data: memoryview) -> int:
    """The offset of the first item in a message of a sink with ``pass_tags`` on."""
    try:
        magic, version, _, tags = TAG_HEADER.unpack_from(data)
        if (magic, version) != (TAG_MAGIC, TAG_VERSION):
            raise WireError(f"no GNU Radio tag header (starts {bytes(data[:3]).hex()}; "
                            "is the sink's pass_tags off? then set radio.options.pass_tags: "
                            "false)")
        pos = TAG_HEADER.size
        for _ in range(tags):
            pos += TAG_OFFSET.size
            for _ in range(3):  # key, value, srcid
                pos = _pmt_end(data, pos)
    except (struct.error, IndexError) as e:
        raise WireError("a tag header cut short") from e
    if pos > len(data):
        raise WireError("a tag header cut short")
    return pos


def items(message: memoryview, dtype: np.dtype[Any], pass_tags: bool) -> npt.NDArray[Any]:
    """The items of one data frame, as the sink's ``dtype``."""
    start = skip_tag_header(message) if pass_tags else 0
    size = len(message) - start
    if size % dtype.itemsize:
        hint = "" if pass_tags else ("; is the sink's pass_tags on? then set "
                                     "radio.options.pass_tags: true")
        raise WireError(f"a message of {size} bytes is not a whole number of "
                        f"{dtype.itemsize}-byte {dtype.name} items (the sink's type or vector "
                        f"length differ{hint})")
    return np.frombuffer(message, dtype=dtype, offset=start)


@dataclass(kw_only=True)
class Collection:
    """The items of one reading as they arrive (monotonic seconds throughout): complete at
    ``items_needed`` items once ``until_s`` has passed; the arrival times of the first and the
    last message taken."""

    items_needed: int
    started_s: float
    until_s: float
    done: Callable[[Collection | BaseException], None]
    chunks: list[npt.NDArray[Any]] = field(default_factory=list)
    count: int = 0
    first_s: float = math.nan
    last_s: float = math.nan

    def add(self, chunk: npt.NDArray[Any], t_s: float) -> bool:
        """Take a message's items; True when the reading is complete."""
        if self.count == 0:
            self.first_s = t_s
        self.chunks.append(chunk.copy())
        self.count += chunk.size
        self.last_s = t_s
        return self.count >= self.items_needed and t_s >= self.until_s

    def quiet_s(self, now_s: float) -> float:
        """Seconds since the last message taken, or since the start before the first."""
        return now_s - (self.last_s if self.count else self.started_s)

    def values(self) -> npt.NDArray[Any]:
        """Every item taken, in arrival order."""
        return np.concatenate(self.chunks)


class Subscriber:
    """A SUB socket on a GNU Radio PUB sink, drained by a daemon thread that owns it: each
    message is stamped on arrival and given to the reading in progress, or dropped."""

    def __init__(self, *, address: str, dtype: np.dtype[Any], pass_tags: bool, key: str,
                 timeout_s: float) -> None:
        lib = _import()
        self.address, self.dtype, self.pass_tags, self.key, self.timeout_s = (
            address, dtype, pass_tags, key, timeout_s)
        self._zmq = lib
        self._context = lib.Context()
        self._socket: zmq.Socket[Any] = self._context.socket(lib.SUB)
        try:
            self._socket.setsockopt(lib.LINGER, 0)
            self._socket.setsockopt(lib.SUBSCRIBE, key.encode())
            self._socket.connect(address)
        except lib.ZMQError as e:
            self._socket.close()
            self._context.term()
            raise ConfigError("radio.options.address", f"{address!r}: {e}") from e
        self._lock = threading.Lock()
        self._collection: Collection | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=f"zmq {address}", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        poller = self._zmq.Poller()
        poller.register(self._socket, self._zmq.POLLIN)
        try:
            while not self._stop.is_set():
                if poller.poll(POLL_S * 1000):
                    frames = self._socket.recv_multipart(copy=False)
                    self._received(frames[-1].buffer, time.monotonic())
                else:
                    self._check_silence(time.monotonic())
        finally:
            self._socket.close()
            self._context.term()

    def _received(self, data: memoryview, t_s: float) -> None:
        with self._lock:
            collection = self._collection
            if collection is None:
                return
            try:
                complete = collection.add(items(data, self.dtype, self.pass_tags), t_s)
            except WireError as e:
                self._finish(ReceiverError(f"zmq {self.address}: {e}"))
                return
            if complete:
                self._finish(collection)

    def _check_silence(self, now_s: float) -> None:
        with self._lock:
            collection = self._collection
            if collection is not None and collection.quiet_s(now_s) > self.timeout_s:
                got = (f"{collection.count} of {collection.items_needed} items, then "
                       if collection.count else "")
                key = f" with key {self.key!r}" if self.key else ""
                self._finish(ReceiverError(
                    f"zmq {self.address}: {got}no message{key} for {self.timeout_s:g} s "
                    "(radio.options.timeout_s): is the flowgraph running, its PUB sink at "
                    "that address?"))

    def _finish(self, result: Collection | BaseException) -> None:
        """Hand ``result`` to the waiting reading and end it (the lock held)."""
        if self._collection is not None:
            self._collection.done(result)
            self._collection = None

    async def collect(self, items_needed: int, min_duration_s: float) -> Collection:
        """The items arriving from now on: at least ``items_needed``, until at least
        ``min_duration_s`` seconds from now; ReceiverError after ``timeout_s`` without a
        message. Never blocks the event loop: the thread settles a future."""
        loop = asyncio.get_running_loop()
        future: asyncio.Future[Collection] = loop.create_future()

        def done(result: Collection | BaseException) -> None:
            loop.call_soon_threadsafe(_settle, future, result)

        now_s = time.monotonic()
        collection = Collection(items_needed=items_needed, started_s=now_s,
                                until_s=now_s + min_duration_s, done=done)
        with self._lock:
            if self._collection is not None:
                raise ReceiverError(f"zmq {self.address}: a reading is already in progress")
            self._collection = collection
        try:
            return await future
        finally:  # cancelled (the caller's timeout): stop collecting
            with self._lock:
                if self._collection is collection:
                    self._collection = None

    def close(self) -> None:
        """Stop the thread (it closes the socket); blocks up to ``POLL_S``."""
        self._stop.set()
        self._thread.join()


def _settle(future: asyncio.Future[Collection], result: Collection | BaseException) -> None:
    if future.done():  # cancelled: the reading timed out in the caller
        return
    if isinstance(result, BaseException):
        future.set_exception(result)
    else:
        future.set_result(result)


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
        zmq = _import()
    except ConfigError as e:
        return False, e.problem
    return True, (f"pyzmq {zmq.__version__} (libzmq {zmq.zmq_version()}): a GNU Radio ZMQ "
                  "PUB sink")
