"""Cursor-on-Target from a followed field log, received by real UDP and TCP listeners on
127.0.0.1 and parsed as XML."""

from __future__ import annotations

import asyncio
import contextlib
import socket
import subprocess
import sys
import xml.etree.ElementTree as ET
from datetime import UTC, datetime
from pathlib import Path

import pytest
from view_logs import ROOT, estimate, measurement, vehicle, write_log

from companion.cot import (
    ESTIMATE_TYPE,
    UNKNOWN_ERROR_M,
    VEHICLE_TYPE,
    CotTarget,
    parse_cot_url,
    run_cot,
)
from companion.errors import ConfigError


def _time(text: str) -> datetime:
    return datetime.fromisoformat(text.replace("Z", "+00:00"))


def _check(xml: bytes) -> ET.Element:
    event = ET.fromstring(xml)
    assert event.tag == "event"
    assert event.get("version") == "2.0"
    assert _time(event.get("stale", "")) > _time(event.get("time", ""))
    return event


async def _udp_events(path: Path, uid: str, count: int) -> list[ET.Element]:
    """The first ``count`` CoT events of ``path`` as a UDP listener on 127.0.0.1 receives
    them from :func:`run_cot`; then asserts that nothing more comes within 0.3 s."""
    listener = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    listener.bind(("127.0.0.1", 0))
    listener.setblocking(False)
    loop = asyncio.get_running_loop()
    task = asyncio.create_task(run_cot(path, CotTarget("udp", "127.0.0.1",
                                                       listener.getsockname()[1]), uid))
    try:
        got = [_check(await asyncio.wait_for(loop.sock_recv(listener, 65536), 5))
               for _ in range(count)]
        with pytest.raises(TimeoutError):
            await asyncio.wait_for(loop.sock_recv(listener, 65536), 0.3)
    finally:
        task.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await task
        listener.close()
    return got


async def test_a_finished_log_is_its_newest_vehicle_and_emitter(tmp_path: Path) -> None:
    """A finished log, read at once, sends one vehicle (its last position, stamped with its own
    time: stale already) and one emitter (the last primary estimate, stamped now), not the
    burst of every record in between."""
    path = tmp_path / "f.jsonl"
    writer = write_log(path, 2)
    writer.write_all([estimate(2, radius_m=None)])  # no radius: ce says unknown
    writer.close()
    sent = datetime.now(UTC)
    got = await _udp_events(path, "paper", 2)  # and nothing more
    assert [e.get("uid") for e in got] == ["paper-vehicle", "paper-emitter"]
    vehicle, emitter = got
    assert vehicle.get("type") == VEHICLE_TYPE == "a-f-A-M-H-Q"  # a multicopter: rotary wing
    assert vehicle.get("how") == "m-g"  # its GPS position
    point = vehicle.find("point")
    assert point is not None
    m = measurement(1)
    assert float(point.get("lat", "")) == pytest.approx(m.lat_deg, abs=1e-7)
    assert float(point.get("lon", "")) == pytest.approx(m.lon_deg, abs=1e-7)
    assert float(point.get("hae", "")) == pytest.approx(100.0 + m.alt_rel_m)
    assert _time(vehicle.get("time", "")) == _time(m.t_utc)  # its own time, not now
    assert _time(vehicle.get("stale", "")) < sent  # a finished flight's vehicle: gone
    track = vehicle.find("detail/track")
    assert track is not None
    assert float(track.get("course", "")) == pytest.approx(90.0)  # 30 m east in 1 s
    assert float(track.get("speed", "")) == pytest.approx(30.0)
    assert emitter.get("type") == ESTIMATE_TYPE
    assert emitter.get("how") == "m-f"  # computed from the readings, not a GPS fix
    assert _time(emitter.get("time", "")) >= sent.replace(microsecond=0)  # the answer now
    epoint = emitter.find("point")
    assert epoint is not None
    assert float(epoint.get("ce", "")) == UNKNOWN_ERROR_M  # the newest: no radius


async def test_a_growing_log_sends_each_new_estimate(tmp_path: Path) -> None:
    """Lines appended while the log is followed reach the listener as they come: the
    emitter's circular error is the new estimate's 95 % radius, not the CRLB."""
    path = tmp_path / "f.jsonl"
    writer = write_log(path, 1)
    listener = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    listener.bind(("127.0.0.1", 0))
    listener.setblocking(False)
    loop = asyncio.get_running_loop()
    task = asyncio.create_task(run_cot(path, CotTarget("udp", "127.0.0.1",
                                                       listener.getsockname()[1]), "live"))

    async def receive() -> ET.Element:
        return _check(await asyncio.wait_for(loop.sock_recv(listener, 65536), 5))

    try:
        assert [(await receive()).get("uid") for _ in range(2)] == ["live-vehicle",
                                                                   "live-emitter"]
        writer.write_all([estimate(1, radius_m=30.0)])
        point = (await receive()).find("point")
        assert point is not None
        assert float(point.get("ce", "")) == pytest.approx(30.0)
    finally:
        writer.close()
        task.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await task
        listener.close()


async def test_vehicle_records_send_the_vehicle_with_heading_and_battery(tmp_path: Path) -> None:
    """With vehicle records in the log, the vehicle's track is theirs (heading, ground speed,
    battery in the remarks) and the measurements no longer send it."""
    path = tmp_path / "f.jsonl"
    writer = write_log(path, 0)
    writer.write(vehicle(0))
    writer.write(measurement(0))
    writer.write_all([estimate(0)])
    writer.write(vehicle(1))
    writer.close()
    got = await _udp_events(path, "p", 2)  # and nothing for the measurement
    assert [e.get("uid") for e in got] == ["p-vehicle", "p-emitter"]
    last = got[0]  # the newest vehicle record
    point, track = last.find("point"), last.find("detail/track")
    assert point is not None
    assert track is not None
    assert float(point.get("lat", "")) == pytest.approx(vehicle(1).lat_deg, abs=1e-7)
    assert float(track.get("course", "")) == pytest.approx(10.0)
    assert float(track.get("speed", "")) == pytest.approx(10.0)
    assert last.findtext("detail/remarks") == "battery 86 %, link ok, MISSION"


async def test_tcp_receiver_gets_the_events_as_a_stream(tmp_path: Path) -> None:
    path = tmp_path / "f.jsonl"
    write_log(path, 1).close()
    received: asyncio.Queue[bytes] = asyncio.Queue()

    async def handle(reader: asyncio.StreamReader, w: asyncio.StreamWriter) -> None:
        await received.put(await reader.readuntil(b"</event>"))
        await received.put(await reader.readuntil(b"</event>"))
        w.close()

    server = await asyncio.start_server(handle, "127.0.0.1", 0)
    port = server.sockets[0].getsockname()[1]
    task = asyncio.create_task(run_cot(path, CotTarget("tcp", "127.0.0.1", port), "t"))
    try:
        first = _check(await asyncio.wait_for(received.get(), 5))
        second = _check(await asyncio.wait_for(received.get(), 5))
    finally:
        task.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await task
        server.close()
        await server.wait_closed()
    assert [first.get("uid"), second.get("uid")] == ["t-vehicle", "t-emitter"]


def test_companion_view_sends_a_finished_log_to_tak(tmp_path: Path) -> None:
    """``companion view LOG --cot URL``: the log's last vehicle and estimate reach a UDP
    listener, their uids prefixed with the header's mission name."""
    path = tmp_path / "f.jsonl"
    write_log(path, 2).close()
    listener = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    listener.bind(("127.0.0.1", 0))
    listener.settimeout(30)
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        page_port = s.getsockname()[1]
    view = subprocess.Popen(
        [sys.executable, "-m", "companion.cli", "view", str(path), "--serve",
         f"127.0.0.1:{page_port}", "--cot", f"udp://127.0.0.1:{listener.getsockname()[1]}"],
        cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        got = [_check(listener.recv(65536)) for _ in range(2)]
    finally:
        view.terminate()
        view.communicate(timeout=10)
        listener.close()
    assert [e.get("uid") for e in got] == ["paper-vehicle", "paper-emitter"]


def test_cot_urls() -> None:
    assert parse_cot_url("udp://239.2.3.1:6969") == CotTarget("udp", "239.2.3.1", 6969)
    assert parse_cot_url("udp://239.2.3.1:6969").multicast
    assert not parse_cot_url("tcp://10.0.0.5:8087").multicast
    for bad in ("http://x:1", "udp://host", "239.2.3.1:6969", "udp://h:port"):
        with pytest.raises(ConfigError, match="--cot: expected udp://HOST:PORT"):
            parse_cot_url(bad)
