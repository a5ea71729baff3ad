"""The zmq driver against real ZMQ PUB sockets on 127.0.0.1: a pyzmq publisher that sends what
GNU Radio's PUB Sink sends (raw little-endian items; a tag header with pass_tags; a key frame
first with a key), and once Debian's GNU Radio itself (tests/gr_zmq_flowgraph.py)."""

from __future__ import annotations

import asyncio
import json
import math
import socket
import struct
import subprocess
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
import numpy.typing as npt
import pytest
import zmq

from companion.channel import PathLossModel
from companion.cli import main
from companion.errors import ConfigError, ReceiverError
from companion.radio.driver import RadioContext
from companion.radio.gnuradio_zmq import driver, wire
from companion.radio.gnuradio_zmq.driver import ZmqIqRadio, ZmqPowerRadio, from_options

FS_HZ = 256e3
TONE_HZ = 40e3
TONE_AMPLITUDE = 0.1
NOISE_POWER = 1e-4  # total over the sample rate, full-scale units: -40 dBFS
BANDWIDTH_HZ = 20e3
CONTEXT = RadioContext(channel=PathLossModel(tx_power_dbm=0, pl0_db=40), target_enu_m=(0, 0, 0),
                       seed=0)
FLOWGRAPH = Path(__file__).resolve().parents[1] / "gr_zmq_flowgraph.py"
SYSTEM_PYTHON = "/usr/bin/python3"

Items = Callable[[int, int], npt.NDArray[np.generic]]
"""(index of the first item, count) -> the items of one message."""


def free_port() -> int:
    with socket.create_server(("127.0.0.1", 0)) as s:
        return int(s.getsockname()[1])


def pmt_symbol(name: str) -> bytes:
    return b"\x02" + struct.pack(">H", len(name)) + name.encode()


def pmt_tuple(*parts: bytes) -> bytes:
    return b"\x0c" + struct.pack(">I", len(parts)) + b"".join(parts)


# tags as UHD and friends send them, serialized as pmt_serialize.cc does (big-endian)
RX_TIME = (pmt_symbol("rx_time"),
           pmt_tuple(b"\x0b" + struct.pack(">Q", 1_700_000_000), b"\x04" + struct.pack(">d", 0.25)),
           pmt_symbol("usrp_source1"))
RX_FREQ = (pmt_symbol("rx_freq"), b"\x04" + struct.pack(">d", 433.92e6), b"\x01")
TAPS = (pmt_symbol("taps"),  # an f32 uniform vector and a pair of an int32 and a dict
        b"\x0a\x08" + struct.pack(">I", 3) + b"\x01\x00" + struct.pack(">3f", 1, 2, 3),
        b"\x07\x03" + struct.pack(">i", -5) + b"\x09\x06\x06")


def tag_header(offset: int, tags: list[tuple[int, tuple[bytes, bytes, bytes]]]) -> bytes:
    """gen_tag_header() of gr-zeromq 3.10: magic, version, offset, count (host order), then
    each tag's offset and its key, value and srcid PMTs."""
    return (struct.pack("<HBQQ", 0x5FF0, 1, offset, len(tags))
            + b"".join(struct.pack("<Q", at) + b"".join(pmts) for at, pmts in tags))


class Publisher:
    """A GNU Radio ZMQ PUB Sink stand-in: a thread bound to 127.0.0.1 sending ``chunk`` items
    per message at ``items_per_s`` (or as fast as it can, None), raw little-endian, with the
    tag header (three tags on the first message, none after) when ``pass_tags``, behind a key
    frame when ``key``. ``items`` can be swapped while it runs; ``silence()`` stops sending, and
so does sending ``pause_after`` items (then ``paused`` is set)."""

    def __init__(self, items: Items, *, items_per_s: float | None, chunk: int = 4096,
                 pass_tags: bool = False, key: bytes = b"",
                 pause_after: int | None = None) -> None:
        self.items, self.items_per_s, self.chunk = items, items_per_s, chunk
        self.pass_tags, self.key, self.pause_after = pass_tags, key, pause_after
        self.paused = threading.Event()
        self.port = free_port()
        self.address = f"tcp://127.0.0.1:{self.port}"
        self.sent = 0
        self._context = zmq.Context()
        self._socket = self._context.socket(zmq.PUB)
        self._socket.setsockopt(zmq.LINGER, 0)
        self._socket.bind(self.address)
        self._sending = threading.Event()
        self._sending.set()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _message(self) -> bytes:
        data = np.ascontiguousarray(self.items(self.sent, self.chunk)).tobytes()
        if self.pass_tags:
            tags = ([(0, RX_TIME), (7, RX_FREQ), (100, TAPS)] if self.sent == 0 else [])
            data = tag_header(self.sent, tags) + data
        return data

    def _run(self) -> None:
        due_s: float | None = None  # when the next message is due (paced from each resume)
        try:
            while not self._stop.is_set():
                if not self._sending.is_set():
                    due_s = None
                    self._stop.wait(0.01)
                    continue
                due_s = time.monotonic() if due_s is None else due_s
                data = self._message()
                self._socket.send_multipart([self.key, data] if self.key else [data])
                self.sent += self.chunk
                if self.sent == self.pause_after:
                    self.silence()
                    self.paused.set()
                if self.items_per_s is not None:
                    due_s += self.chunk / self.items_per_s
                    self._stop.wait(max(0.0, due_s - time.monotonic()))
        finally:
            self._socket.close()
            self._context.term()

    def silence(self) -> None:
        self._sending.clear()

    def resume(self) -> None:
        self._sending.set()

    def close(self) -> None:
        self._stop.set()
        self._thread.join()


@pytest.fixture
def publish() -> Iterator[Callable[..., Publisher]]:
    started: list[Publisher] = []

    def start(items: Items, **kwargs: object) -> Publisher:
        started.append(Publisher(items, **kwargs))  # type: ignore[arg-type]
        return started[-1]

    yield start
    for p in started:
        p.close()


def tone_and_noise(seed: int = 0) -> Items:
    """The tone at TONE_HZ plus complex Gaussian noise of NOISE_POWER, as complex64."""
    rng = np.random.default_rng(seed)

    def items(start: int, n: int) -> npt.NDArray[np.complex64]:
        t = (start + np.arange(n)) / FS_HZ
        noise = rng.normal(size=(2, n)) * math.sqrt(NOISE_POWER / 2)
        x = TONE_AMPLITUDE * np.exp(2j * np.pi * TONE_HZ * t) + noise[0] + 1j * noise[1]
        return x.astype("<c8")

    return items


def constant(values: list[float]) -> Items:
    """A float32 stream repeating ``values``."""
    pattern = np.asarray(values, dtype="<f4")
    return lambda start, n: pattern[(start + np.arange(n)) % pattern.size]


def iq_options(address: str, **extra: object) -> dict[str, object]:
    return {"address": address, "format": "complex64", "sample_rate_hz": FS_HZ,
            "bandwidth_hz": BANDWIDTH_HZ, "offset_hz": TONE_HZ, "calibration_db": -50.0,
            **extra}


# the band power the IQ core should read: the tone plus the noise that falls in the band
IN_BAND_NOISE = NOISE_POWER * BANDWIDTH_HZ / FS_HZ
EXPECTED_DBFS = 10 * math.log10(TONE_AMPLITUDE**2 + IN_BAND_NOISE)
EXPECTED_QUALITY_DB = 10 * math.log10((TONE_AMPLITUDE**2 + IN_BAND_NOISE) / IN_BAND_NOISE)


@pytest.mark.parametrize(("pass_tags", "key"), [(False, b""), (True, b""), (True, b"iq")],
                         ids=["raw", "tags", "tags-and-key"])
async def test_complex64_tone_and_noise_read_at_their_power(publish: Callable[..., Publisher],
                                                            pass_tags: bool, key: bytes) -> None:
    publisher = publish(tone_and_noise(), items_per_s=FS_HZ, pass_tags=pass_tags, key=key)
    radio = from_options(iq_options(publisher.address, pass_tags=pass_tags,
                                    key=key.decode()), CONTEXT)
    assert isinstance(radio, ZmqIqRadio)
    try:
        called_s = time.monotonic()
        capture = await radio.capture((0.0, 0.0, 0.0), samples=2, dwell_s=0.0)
        second = await radio.read((0.0, 0.0, 0.0), samples=1, dwell_s=0.0)
    finally:
        await radio.close()
    assert capture.iq.size == 2 * 16 * 1024
    assert capture.power.power_dbfs == pytest.approx(EXPECTED_DBFS, abs=0.2)
    assert capture.reading.rssi_dbm == pytest.approx(EXPECTED_DBFS - 50.0, abs=0.2)
    assert capture.reading.quality == pytest.approx(EXPECTED_QUALITY_DB, abs=1.0)
    assert (capture.reading.samples, capture.reading.saturated) == (2, False)
    assert second.rssi_dbm == pytest.approx(EXPECTED_DBFS - 50.0, abs=0.2)
    assert radio.span_mono_s is not None
    assert radio.span_mono_s[0] >= called_s


async def test_complex64_noise_alone_has_a_quality_near_0_db(
        publish: Callable[..., Publisher]) -> None:
    rng = np.random.default_rng(3)

    def noise(start: int, n: int) -> npt.NDArray[np.complex64]:
        x = rng.normal(size=(2, n)) * math.sqrt(NOISE_POWER / 2)
        return (x[0] + 1j * x[1]).astype("<c8")

    publisher = publish(noise, items_per_s=FS_HZ)
    radio = from_options(iq_options(publisher.address), CONTEXT)
    try:
        reading = await radio.read((0.0, 0.0, 0.0), samples=4, dwell_s=0.0)
    finally:
        await radio.close()
    assert reading.rssi_dbm == pytest.approx(10 * math.log10(IN_BAND_NOISE) - 50.0, abs=0.3)
    assert reading.quality == pytest.approx(0.0, abs=0.6)



async def test_a_band_that_leaves_no_room_for_a_noise_estimate_has_no_quality(
        publish: Callable[..., Publisher]) -> None:
    publisher = publish(tone_and_noise(), items_per_s=FS_HZ)
    radio = from_options(iq_options(publisher.address, bandwidth_hz=FS_HZ, offset_hz=0.0),
                         CONTEXT)
    try:
        reading = await radio.read((0.0, 0.0, 0.0), samples=1, dwell_s=0.0)
    finally:
        await radio.close()
    assert reading.rssi_dbm == pytest.approx(10 * math.log10(TONE_AMPLITUDE**2 + NOISE_POWER)
                                             - 50.0, abs=0.2)
    assert reading.quality is None

@pytest.mark.parametrize(("scale", "values"), [("db", [-60.0, -50.0]), ("linear", [1e-6, 1e-5])])
async def test_float32_stream_averages_in_linear_power(publish: Callable[..., Publisher],
                                                       scale: str, values: list[float]) -> None:
    publisher = publish(constant(values), items_per_s=2000, chunk=10)
    radio = from_options({"address": publisher.address, "format": "float32", "scale": scale,
                          "calibration_db": -3.0}, CONTEXT)
    assert isinstance(radio, ZmqPowerRadio)
    try:
        reading = await radio.read((0.0, 0.0, 0.0), samples=20, dwell_s=0.0)
    finally:
        await radio.close()
    # the mean of 1e-6 and 1e-5 is -52.6 dB; the mean of the dB values would be -55
    assert reading.rssi_dbm == pytest.approx(10 * math.log10(5.5e-6) - 3.0, abs=1e-4)
    assert 20 <= reading.samples < 30  # whole messages of 10 items: the first two or three
    assert reading.quality is None


async def test_float32_dwell_takes_every_item_arriving_during_it(
        publish: Callable[..., Publisher]) -> None:
    publisher = publish(constant([-70.0]), items_per_s=200, chunk=10)
    radio = from_options({"address": publisher.address, "format": "float32", "scale": "db"},
                         CONTEXT)
    try:
        called_s = time.monotonic()
        reading = await radio.read((0.0, 0.0, 0.0), samples=1, dwell_s=0.5)
    finally:
        await radio.close()
    assert reading.rssi_dbm == pytest.approx(-70.0, abs=1e-4)
    assert radio.span_mono_s is not None
    first_s, last_s = radio.span_mono_s
    assert called_s <= first_s < called_s + 0.2  # messages come every 50 ms
    assert last_s >= called_s + 0.5
    assert 80 <= reading.samples <= 130  # 0.5 s at 200 items/s


async def test_a_reading_is_over_what_arrives_after_the_call_not_a_backlog(
        publish: Callable[..., Publisher]) -> None:
    # 2000 messages at -90 dB as fast as they go while nobody reads (zmq would hold 1000 of them
    # for a subscriber that does not drain its socket), then -40 dB at a steady pace
    publisher = publish(constant([-90.0]), items_per_s=None, chunk=1000, pause_after=2_000_000)
    radio = from_options({"address": publisher.address, "format": "float32", "scale": "db"},
                         CONTEXT)
    try:
        assert await asyncio.to_thread(publisher.paused.wait, 60)
        publisher.items, publisher.items_per_s = constant([-40.0]), 50_000.0
        await asyncio.sleep(0.5)  # the receiver thread has dropped the backlog by now
        publisher.resume()
        reading = await radio.read((0.0, 0.0, 0.0), samples=5, dwell_s=0.0)
    finally:
        await radio.close()
    assert reading.rssi_dbm == pytest.approx(-40.0, abs=1e-4)


async def test_a_silent_publisher_is_a_clear_receiver_error(
        publish: Callable[..., Publisher]) -> None:
    publisher = publish(constant([-60.0]), items_per_s=1000, chunk=10)
    radio = from_options({"address": publisher.address, "format": "float32", "scale": "db",
                          "timeout_s": 0.3}, CONTEXT)
    try:
        assert (await radio.read((0.0, 0.0, 0.0), samples=1, dwell_s=0.0)).rssi_dbm == (
            pytest.approx(-60.0))
        publisher.silence()
        await asyncio.sleep(0.1)
        started = time.monotonic()
        with pytest.raises(ReceiverError, match=rf"^zmq {publisher.address}: no message for "
                                                r"0\.3 s \(radio\.options\.timeout_s\): is the "
                                                r"flowgraph running"):
            await radio.read((0.0, 0.0, 0.0), samples=1, dwell_s=0.0)
        assert 0.3 <= time.monotonic() - started < 1.0  # the silence check runs every 50 ms
        publisher.resume()  # the driver reads again once the flowgraph is back
        assert (await radio.read((0.0, 0.0, 0.0), samples=1, dwell_s=0.0)).rssi_dbm == (
            pytest.approx(-60.0))
    finally:
        await radio.close()


async def test_nothing_at_the_address_times_out_too() -> None:
    radio = from_options(iq_options(f"tcp://127.0.0.1:{free_port()}", timeout_s=0.2), CONTEXT)
    try:
        with pytest.raises(ReceiverError, match=r"no message for 0\.2 s"):
            await radio.read((0.0, 0.0, 0.0), samples=1, dwell_s=0.0)
    finally:
        await radio.close()


async def test_a_reading_cancelled_by_the_callers_timeout_leaves_the_driver_ready(
        publish: Callable[..., Publisher]) -> None:
    # the flight loop wraps each read in asyncio.timeout(radio.read_timeout_s + dwell_s)
    publisher = publish(constant([-60.0]), items_per_s=1000, chunk=10)
    radio = from_options({"address": publisher.address, "format": "float32", "scale": "db",
                          "timeout_s": 30.0}, CONTEXT)
    try:
        publisher.silence()
        with pytest.raises(TimeoutError):
            async with asyncio.timeout(0.2):
                await radio.read((0.0, 0.0, 0.0), samples=1, dwell_s=0.0)
        publisher.resume()
        reading = await radio.read((0.0, 0.0, 0.0), samples=1, dwell_s=0.0)
    finally:
        await radio.close()
    assert reading.rssi_dbm == pytest.approx(-60.0)


async def test_the_event_loop_runs_while_a_reading_collects(
        publish: Callable[..., Publisher]) -> None:
    publisher = publish(tone_and_noise(), items_per_s=FS_HZ)
    radio = from_options(iq_options(publisher.address), CONTEXT)
    gaps: list[float] = []

    async def tick() -> None:
        last = time.monotonic()
        while True:
            await asyncio.sleep(0.005)
            now = time.monotonic()
            gaps.append(now - last)
            last = now

    ticker = asyncio.create_task(tick())
    try:
        # a second of IQ: 250 FFT blocks collected, then measured in a worker thread
        reading = await radio.read((0.0, 0.0, 0.0), samples=1, dwell_s=1.0)
    finally:
        ticker.cancel()
        await radio.close()
    assert reading.rssi_dbm == pytest.approx(EXPECTED_DBFS - 50.0, abs=0.2)
    assert len(gaps) > 50
    assert max(gaps) < 0.25  # a read that blocked the loop would stall it for the whole second


async def test_a_tagged_stream_read_as_untagged_says_to_set_pass_tags(
        publish: Callable[..., Publisher]) -> None:
    publisher = publish(tone_and_noise(), items_per_s=FS_HZ, pass_tags=True)
    radio = from_options(iq_options(publisher.address), CONTEXT)
    try:
        with pytest.raises(ReceiverError, match=r"is not a whole number of 8-byte complex64 "
                                                r"items .*set radio\.options\.pass_tags: true"):
            # the first message (three tags) is missed while connecting: later ones have 19
            # header bytes
            await radio.read((0.0, 0.0, 0.0), samples=1, dwell_s=0.0)
    finally:
        await radio.close()


async def test_an_untagged_stream_read_as_tagged_says_so(
        publish: Callable[..., Publisher]) -> None:
    publisher = publish(tone_and_noise(), items_per_s=FS_HZ)
    radio = from_options(iq_options(publisher.address, pass_tags=True), CONTEXT)
    try:
        with pytest.raises(ReceiverError, match=r"no GNU Radio tag header .*pass_tags: false"):
            await radio.read((0.0, 0.0, 0.0), samples=1, dwell_s=0.0)
    finally:
        await radio.close()


def test_the_tag_header_is_skipped_exactly() -> None:
    header = tag_header(4096, [(0, RX_TIME), (7, RX_FREQ), (100, TAPS)])
    items = np.arange(6, dtype="<f4")
    message = memoryview(header + items.tobytes())
    assert wire.skip_tag_header(message) == len(header)
    assert wire.items(message, np.dtype("<f4"), pass_tags=True).tolist() == items.tolist()
    with pytest.raises(wire.WireError, match="cut short"):
        wire.skip_tag_header(memoryview(header[:-1]))


GOOD = {"address": "tcp://127.0.0.1:5555", "format": "float32", "scale": "db"}


@pytest.mark.parametrize(("options", "message"), [
    ({}, r"radio\.options\.format: required: complex64 \(raw IQ"),
    ({"format": "complex128"}, r"radio\.options\.format: required"),
    ({**GOOD, "address": None}, r"radio\.options\.address: required: the PUB sink's address"),
    ({**GOOD, "address": "127.0.0.1:5555"}, r"radio\.options\.address: required"),
    ({**GOOD, "address": "tcp://no such host:5555"}, r"radio\.options\.address: 'tcp://no "),
    ({**GOOD, "scale": "dBm"}, r"radio\.options\.scale: required with format float32: db"),
    ({**GOOD, "pass_tags": "yes"}, r"radio\.options\.pass_tags: must be true or false"),
    ({**GOOD, "key": 3}, r"radio\.options\.key: must be a string"),
    ({**GOOD, "timeout_s": 0}, r"radio\.options\.timeout_s: must be a number > 0"),
    ({**GOOD, "calibration_db": {20: -60}}, r"radio\.options\.calibration_db: must be a number"),
    ({**GOOD, "bandwidth_hz": 1e4}, r"radio\.options\.bandwidth_hz: unknown option of the zmq "
                                    r"driver \(known with format float32: address, "),
    ({"address": GOOD["address"], "format": "complex64", "bandwidth_hz": 1e4},
     r"radio\.options\.sample_rate_hz: required with format complex64"),
    ({**GOOD, "format": "complex64", "sample_rate_hz": 1e5, "scale": "db"},
     r"radio\.options\.scale: unknown option"),
    (iq_options("tcp://127.0.0.1:5555", sample_rate_hz=-1.0),
     r"radio\.options\.sample_rate_hz: must be a number > 0"),
    (iq_options("tcp://127.0.0.1:5555", bandwidth_hz=300e3),
     r"radio\.options\.bandwidth_hz: the band \+40000 Hz \+- 150000 Hz does not fit"),
    (iq_options("tcp://127.0.0.1:5555", center_hz=-1.0),
     r"radio\.options\.center_hz: must be a number >= 0"),
    ({**iq_options("tcp://127.0.0.1:5555"), "bandwidth_hz": None},
     r"radio\.options\.bandwidth_hz: must be a number > 0"),
])
def test_bad_options_are_one_line_config_errors(options: dict[str, object],
                                                message: str) -> None:
    with pytest.raises(ConfigError, match=f"^{message}") as error:
        from_options(options, CONTEXT)
    assert "\n" not in str(error.value)


def test_radio_measure_prints_the_power_and_the_quality(
        publish: Callable[..., Publisher], capsys: pytest.CaptureFixture[str]) -> None:
    publisher = publish(tone_and_noise(), items_per_s=FS_HZ)
    options = iq_options(publisher.address)
    assert main(["radio", "measure", "zmq", *(f"-o{k}={v}" for k, v in options.items())]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["power_dbfs"] == pytest.approx(EXPECTED_DBFS, abs=0.2)
    assert result["quality"] == pytest.approx(EXPECTED_QUALITY_DB, abs=1.0)


def test_status_names_pyzmq() -> None:
    usable, reason = driver.status()
    assert usable
    assert reason.startswith(f"pyzmq {zmq.__version__} (libzmq {zmq.zmq_version()})")


def gnuradio_missing() -> str | None:
    """Why Debian's GNU Radio cannot run the flowgraph here (None: it can)."""
    if not Path(SYSTEM_PYTHON).exists():
        return f"no {SYSTEM_PYTHON}, the interpreter Debian's gnuradio is built for"
    probe = subprocess.run([SYSTEM_PYTHON, "-c", "import gnuradio.zeromq, gnuradio.analog"],
                           capture_output=True, text=True, check=False)
    if probe.returncode:
        last = (probe.stderr.strip().splitlines() or ["?"])[-1]
        return (f"GNU Radio is not importable by {SYSTEM_PYTHON} ({last}); Debian: apt-get "
                "install --no-install-recommends gnuradio (.ci/run does)")
    return None


@pytest.fixture
def flowgraph() -> Iterator[Callable[..., str]]:
    """Start tests/gr_zmq_flowgraph.py with Debian's GNU Radio; returns the sink's address."""
    missing = gnuradio_missing()
    if missing is not None:
        pytest.skip(missing)
    running: list[subprocess.Popen[str]] = []

    def start(*args: str) -> str:
        address = f"tcp://127.0.0.1:{free_port()}"
        process = subprocess.Popen([SYSTEM_PYTHON, str(FLOWGRAPH), "--address", address,
                                    *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                   text=True)
        running.append(process)
        assert process.stdout is not None
        if process.stdout.readline().strip() != "running":
            pytest.fail(f"the flowgraph did not start: {process.communicate(timeout=10)[1]}")
        return address

    yield start
    for process in running:
        process.terminate()
        _, errors = process.communicate(timeout=10)  # closes the pipes
        assert process.returncode == 0, errors


@pytest.mark.parametrize("tags", [[], ["--pass-tags", "--tag-every", "5000", "--key", "gr"]],
                         ids=["raw", "tags-and-key"])
async def test_gnuradio_flowgraph_complex64(flowgraph: Callable[..., str],
                                            tags: list[str]) -> None:
    address = flowgraph("--format", "complex64", *tags)
    pass_tags = bool(tags)
    radio = from_options(iq_options(address, pass_tags=pass_tags, key="gr" if tags else "",
                                    timeout_s=10.0), CONTEXT)
    try:
        reading = await radio.read((0.0, 0.0, 0.0), samples=4, dwell_s=0.0)
    finally:
        await radio.close()
    assert reading.rssi_dbm == pytest.approx(EXPECTED_DBFS - 50.0, abs=0.2)
    assert reading.quality == pytest.approx(EXPECTED_QUALITY_DB, abs=1.0)


async def test_gnuradio_flowgraph_float32_db(flowgraph: Callable[..., str]) -> None:
    # |x|^2 in dB of noise alone: the mean power is NOISE_POWER, the mean of the dB 2.5 dB less
    address = flowgraph("--format", "float32", "--amplitude", "0")
    radio = from_options({"address": address, "format": "float32", "scale": "db",
                          "timeout_s": 10.0}, CONTEXT)
    try:
        reading = await radio.read((0.0, 0.0, 0.0), samples=50_000, dwell_s=0.0)
    finally:
        await radio.close()
    assert reading.rssi_dbm == pytest.approx(10 * math.log10(NOISE_POWER), abs=0.1)
    assert reading.samples >= 50_000

