"""The rtlsdr driver's rtl_tcp path against an rtl_tcp server on 127.0.0.1 written here."""

from __future__ import annotations

import math
import socket
import struct
import threading
from collections.abc import Iterator

import numpy as np
import pytest

from companion.channel import PathLossModel
from companion.errors import ConfigError, ReceiverError
from companion.radio import make_driver
from companion.radio.driver import RadioContext
from companion.radio.iq_power import IqRadio

FS_HZ = 1.024e6
TONE_HZ = 40e3
CONTEXT = RadioContext(channel=PathLossModel(tx_power_dbm=0, pl0_db=40), target_enu_m=(0, 0, 0),
                       seed=0)


class RtlTcpServer:
    """A one-client rtl_tcp: greeting, 5-byte commands recorded, a tone as 8-bit offset IQ."""

    def __init__(self, amplitude: float, magic: bytes = b"RTL0") -> None:
        self.amplitude, self.magic = amplitude, magic
        self.commands: list[tuple[int, int]] = []
        self._listener = socket.create_server(("127.0.0.1", 0))
        self.port = self._listener.getsockname()[1]
        self._stop = threading.Event()
        self._threads = [threading.Thread(target=self._serve, daemon=True)]
        self._threads[0].start()

    def _iq_bytes(self, start: int, n: int) -> bytes:
        t = (start + np.arange(n)) / FS_HZ
        x = self.amplitude * np.exp(2j * np.pi * TONE_HZ * t)
        iq = np.empty(2 * n)
        iq[0::2], iq[1::2] = x.real, x.imag
        return np.clip(np.round(iq * 127.5 + 127.5), 0, 255).astype(np.uint8).tobytes()

    def _serve(self) -> None:
        conn, _ = self._listener.accept()
        with conn:
            conn.sendall(struct.pack(">4sII", self.magic, 5, 29))  # 5: R820T
            reader = threading.Thread(target=self._read_commands, args=(conn,), daemon=True)
            reader.start()
            self._threads.append(reader)
            sent = 0
            try:
                while not self._stop.is_set():
                    conn.sendall(self._iq_bytes(sent, 16384))
                    sent += 16384
            except OSError:
                pass

    def _read_commands(self, conn: socket.socket) -> None:
        buf = b""
        try:
            while chunk := conn.recv(5 - len(buf)):
                buf += chunk
                if len(buf) == 5:
                    self.commands.append(struct.unpack(">BI", buf))
                    buf = b""
        except OSError:
            pass

    def close(self) -> None:
        self._stop.set()
        self._listener.close()


@pytest.fixture
def server(request: pytest.FixtureRequest) -> Iterator[RtlTcpServer]:
    s = RtlTcpServer(**getattr(request, "param", {"amplitude": 0.1}))
    yield s
    s.close()


def options(port: int, **extra: object) -> dict[str, object]:
    return {"host": "127.0.0.1", "port": port, "center_hz": 433.92e6, "sample_rate_hz": FS_HZ,
            "bandwidth_hz": 200e3, "gain_db": 19.7, "calibration_db": -50.0, **extra}


async def test_reads_the_served_tone_and_tunes_the_dongle(server: RtlTcpServer) -> None:
    radio = make_driver("rtlsdr", options(server.port), CONTEXT)
    assert isinstance(radio, IqRadio)
    try:
        capture = await radio.capture((0.0, 0.0, 0.0), samples=2, dwell_s=0.0)
        second = await radio.read((0.0, 0.0, 0.0), samples=1, dwell_s=0.0)
    finally:
        await radio.close()
    expected_dbfs = 20 * math.log10(0.1)
    assert capture.power.power_dbfs == pytest.approx(expected_dbfs, abs=0.2)
    assert capture.reading.rssi_dbm == pytest.approx(expected_dbfs - 50.0, abs=0.2)
    assert capture.iq.size == 2 * 16 * 1024
    assert not capture.reading.saturated
    assert second.rssi_dbm == pytest.approx(expected_dbfs - 50.0, abs=0.2)
    assert server.commands[:6] == [(2, 1_024_000), (1, 433_920_000), (5, 0), (8, 0), (3, 1),
                                   (4, 197)]


@pytest.mark.parametrize("server", [{"amplitude": 1.5}], indirect=True)
async def test_an_overloaded_dongle_reads_saturated(server: RtlTcpServer) -> None:
    radio = make_driver("rtlsdr", options(server.port, gain_db="auto"), CONTEXT)
    try:
        reading = await radio.read((0.0, 0.0, 0.0), samples=1, dwell_s=0.0)
    finally:
        await radio.close()
    assert reading.saturated
    assert not reading.usable


@pytest.mark.parametrize("server", [{"amplitude": 0.1, "magic": b"HTTP"}], indirect=True)
def test_a_server_that_is_not_rtl_tcp_is_refused(server: RtlTcpServer) -> None:
    with pytest.raises(ReceiverError, match="not an rtl_tcp server"):
        make_driver("rtlsdr", options(server.port), CONTEXT)


def test_nothing_listening_is_a_receiver_error() -> None:
    with socket.create_server(("127.0.0.1", 0)) as s:
        port = s.getsockname()[1]
    with pytest.raises(ReceiverError, match="cannot connect"):
        make_driver("rtlsdr", options(port), CONTEXT)


def test_options_are_checked() -> None:
    with pytest.raises(ConfigError, match="center_hz"):
        make_driver("rtlsdr", {"host": "127.0.0.1", "bandwidth_hz": 1e5}, CONTEXT)
    with pytest.raises(ConfigError, match="does not fit in the sample rate"):
        make_driver("rtlsdr", options(1234, bandwidth_hz=2e6), CONTEXT)
    with pytest.raises(ConfigError, match=r"radio\.options\.gian_db"):
        make_driver("rtlsdr", options(1234, gian_db=3), CONTEXT)


def test_a_local_dongle_needs_pyrtlsdr_or_a_device() -> None:
    from companion.radio import rtlsdr

    _, reason = rtlsdr.status()
    expected = ConfigError if reason.startswith("rtl_tcp only") else ReceiverError
    with pytest.raises(expected, match="rtlsdr"):
        make_driver("rtlsdr", {"center_hz": 100e6, "bandwidth_hz": 1e5}, CONTEXT)
    assert "rtl_tcp" in reason
