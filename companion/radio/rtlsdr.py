"""The ``rtlsdr`` driver: an RTL2832U dongle, local (pyrtlsdr) or served by ``rtl_tcp``.

Options (mission ``radio.options``): ``center_hz`` (required: the tuned centre, Hz),
``bandwidth_hz`` (required: the channel measured about the centre), ``sample_rate_hz``
(default 1.024 MHz), ``gain_db`` (a number, or "auto"), ``ppm`` (frequency correction), and
either ``device_index`` / ``serial`` for a local dongle or ``host`` (and ``port``, default 1234)
for ``rtl_tcp``; the measurement options of :class:`~companion.radio.iq_power.MeasureSettings`
(``offset_hz``, ``fft_size``, ``blocks``, ``calibration_db``) apply too.

The network path needs no library: :class:`RtlTcpSource` speaks the rtl_tcp protocol, a
12-byte greeting (``RTL0``, tuner type, gain count; big-endian uint32) then 5-byte commands
(one byte, one big-endian uint32) one way, and a stream of 8-bit offset-binary I/Q pairs the
other way (code 127.5 is zero).
"""

from __future__ import annotations

import logging
import socket
import struct
from typing import Any

import numpy as np

from companion.errors import ConfigError, ReceiverError
from companion.radio.driver import RadioContext
from companion.radio.iq_power import ComplexArray, IqRadio, missing_package
from companion.radio.tuner import TunerSettings, tuned_options

log = logging.getLogger(__name__)

DEFAULT_RTL_TCP_PORT = 1234
CONNECT_TIMEOUT_S = 5.0
READ_TIMEOUT_S = 5.0
GREETING = struct.Struct(">4sII")
COMMAND = struct.Struct(">BI")
SET_FREQUENCY, SET_SAMPLE_RATE, SET_GAIN_MODE, SET_GAIN, SET_FREQ_CORRECTION = 1, 2, 3, 4, 5
SET_AGC_MODE = 8
PACKAGE = "pyrtlsdr with a librtlsdr it supports (pip install 'sssl-companion[rtlsdr]')"
LIBRARY_ERRORS = (ImportError, AttributeError, OSError)
"""What importing pyrtlsdr raises: no package, no librtlsdr, or a librtlsdr too old for it."""
OPTIONS = ("center_hz", "sample_rate_hz", "gain_db", "ppm", "device_index", "serial", "host",
           "port")


def iq_from_uint8(raw: bytes) -> ComplexArray:
    """8-bit offset-binary interleaved I/Q (rtl_tcp, librtlsdr) to complex in [-1, 1]."""
    codes = (np.frombuffer(raw, dtype=np.uint8).astype(np.float32) - 127.5) / 127.5
    return (codes[0::2] + 1j * codes[1::2]).astype(np.complex64)


class RtlTcpSource:
    """An IqSource reading from an ``rtl_tcp`` server (blocking; the driver calls it from a
    worker thread). Samples queued before a read are discarded, so each read is fresh."""

    def __init__(self, host: str, port: int, tuner: TunerSettings) -> None:
        self.center_hz, self.sample_rate_hz, self.gain_db = (tuner.center_hz,
                                                             tuner.sample_rate_hz, tuner.gain_db)
        try:
            self._sock = socket.create_connection((host, port), timeout=CONNECT_TIMEOUT_S)
        except OSError as e:
            raise ReceiverError(f"rtl_tcp at {host}:{port}: cannot connect ({e})") from e
        self._sock.settimeout(READ_TIMEOUT_S)
        self._stream_bytes = 0  # bytes of I/Q received: its parity keeps I and Q aligned
        try:
            magic, self.tuner_type, self.gain_count = GREETING.unpack(
                self._recv_exactly(GREETING.size))
            if magic != b"RTL0":
                raise ReceiverError(f"rtl_tcp at {host}:{port}: not an rtl_tcp server "
                                    f"(greeting {magic!r})")
            self._command(SET_SAMPLE_RATE, round(tuner.sample_rate_hz))
            self._command(SET_FREQUENCY, round(tuner.center_hz))
            self._command(SET_FREQ_CORRECTION, tuner.ppm & 0xFFFFFFFF)
            self._command(SET_AGC_MODE, 0)
            if tuner.gain_db is None:
                self._command(SET_GAIN_MODE, 0)
            else:
                self._command(SET_GAIN_MODE, 1)
                self._command(SET_GAIN, round(tuner.gain_db * 10))  # tenths of a dB
        except BaseException:
            self._sock.close()
            raise
        log.info("rtl_tcp %s:%d: tuner type %d, %d gains", host, port, self.tuner_type,
                 self.gain_count)

    def _command(self, code: int, value: int) -> None:
        self._sock.sendall(COMMAND.pack(code, value))

    def _recv_exactly(self, size: int) -> bytes:
        buf = bytearray()
        try:
            while len(buf) < size:
                chunk = self._sock.recv(min(size - len(buf), 1 << 16))
                if not chunk:
                    raise ReceiverError("rtl_tcp: the server closed the connection")
                buf += chunk
        except TimeoutError as e:
            raise ReceiverError(f"rtl_tcp: no samples for {READ_TIMEOUT_S} s") from e
        return bytes(buf)

    def _discard_queued(self) -> None:
        """Drop what the socket holds (at most one receive buffer: a fast stream never runs
        dry), so a reading starts with fresh samples."""
        limit = self._sock.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF)
        dropped = 0
        self._sock.setblocking(False)
        try:
            while dropped < limit and (chunk := self._sock.recv(1 << 16)):
                dropped += len(chunk)
        except BlockingIOError:
            pass
        finally:
            self._sock.settimeout(READ_TIMEOUT_S)
            self._stream_bytes += dropped

    def read_iq(self, n: int) -> ComplexArray:
        """``n`` fresh complex samples."""
        self._discard_queued()
        skip = self._stream_bytes % 2  # the queue ended between an I and its Q
        raw = self._recv_exactly(skip + 2 * n)
        self._stream_bytes += len(raw)
        return iq_from_uint8(raw[skip:])

    def close(self) -> None:
        """Close the connection."""
        self._sock.close()


class PyRtlSdrSource:
    """An IqSource on a local dongle through pyrtlsdr (imported only here)."""

    def __init__(self, tuner: TunerSettings, device_index: int = 0,
                 serial: str | None = None) -> None:
        try:
            from rtlsdr import RtlSdr
        except LIBRARY_ERRORS as e:
            raise missing_package(PACKAGE, "rtlsdr", "rtlsdr", e) from e
        try:
            self._sdr = (RtlSdr(serial_number=serial) if serial is not None
                         else RtlSdr(device_index=device_index))
            self._sdr.sample_rate = tuner.sample_rate_hz
            self._sdr.center_freq = tuner.center_hz
            if tuner.ppm:
                self._sdr.freq_correction = tuner.ppm
            self._sdr.gain = "auto" if tuner.gain_db is None else tuner.gain_db
        except OSError as e:  # pyrtlsdr's LibUSBError is an OSError
            raise ReceiverError(f"rtlsdr device {serial or device_index}: {e}") from e
        self.center_hz, self.sample_rate_hz, self.gain_db = (tuner.center_hz,
                                                             tuner.sample_rate_hz, tuner.gain_db)

    def read_iq(self, n: int) -> ComplexArray:
        """``n`` complex samples."""
        return np.asarray(self._sdr.read_samples(n), dtype=np.complex64)

    def close(self) -> None:
        """Release the dongle."""
        self._sdr.close()


def from_options(options: dict[str, Any], context: RadioContext) -> IqRadio:
    """Factory for the registry (see the module docstring for the options)."""
    settings, tuner = tuned_options(options, "rtlsdr", OPTIONS)
    if "host" in options:
        port = options.get("port", DEFAULT_RTL_TCP_PORT)
        if not isinstance(port, int) or not 0 < port < 65536:
            raise ConfigError("radio.options.port", "must be a TCP port number")
        return IqRadio(RtlTcpSource(str(options["host"]), port, tuner), settings)
    index = options.get("device_index", 0)
    if not isinstance(index, int) or index < 0:
        raise ConfigError("radio.options.device_index", "must be an integer >= 0")
    serial = options.get("serial")
    return IqRadio(PyRtlSdrSource(tuner, index, None if serial is None else str(serial)),
                   settings)


def status() -> tuple[bool, str]:
    """Usable (rtl_tcp needs no library) and whether local dongles are too, with the reason."""
    try:
        import rtlsdr  # noqa: F401
    except LIBRARY_ERRORS as e:
        return True, (f"rtl_tcp only: local dongles need {PACKAGE} "
                      f"({type(e).__name__}: {e})")
    return True, "local dongles (pyrtlsdr) and rtl_tcp"
