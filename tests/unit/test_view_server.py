"""The view's server over real loopback HTTP: the page and its assets, the catch-up and the live
stream, a port in use, a slow page dropped, read-only; ``companion view`` as a real process on a
finished log and on one a second process appends to."""

from __future__ import annotations

import asyncio
import json
import socket
import subprocess
import sys
import time
from collections.abc import AsyncIterator
from pathlib import Path

import aiohttp
import pytest
from view_logs import ROOT, measurement, write_log

from companion.errors import ConfigError
from companion.view.follower import LogFollower
from companion.view.server import Hub, parse_serve, serve


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


async def messages(url: str) -> AsyncIterator[dict]:
    """The SSE messages of ``url``/events, parsed."""
    async with aiohttp.ClientSession() as session, session.get(f"{url}/events") as response:
        assert response.headers["Content-Type"] == "text/event-stream"
        async for raw in response.content:
            line = raw.decode().strip()
            if line.startswith("data: "):
                yield json.loads(line[6:])


async def take(stream: AsyncIterator[dict], until: str, timeout_s: float = 5.0) -> list[dict]:
    """Messages up to and including the first of kind ``until``."""
    out: list[dict] = []
    async with asyncio.timeout(timeout_s):
        async for m in stream:
            out.append(m)
            if m["kind"] == until:
                return out
    raise AssertionError("stream ended")


async def test_a_finished_log_is_served_whole_then_followed(tmp_path: Path) -> None:
    path = tmp_path / "f.jsonl"
    writer = write_log(path, 3)
    port = free_port()
    async with serve(path, "127.0.0.1", port):
        url = f"http://127.0.0.1:{port}"
        async with aiohttp.ClientSession() as session:
            async with session.get(url + "/") as page:
                html = await page.text()
            assert '<script src="/static/view.js">' in html
            async with session.get(url + "/static/view.js") as script:
                assert script.status == 200
                assert "EventSource" in await script.text()
            async with session.post(url + "/events") as post:
                assert post.status == 405  # read-only: GET only
        await asyncio.sleep(0.2)  # the hub has read the log
        stream = messages(url)
        catch_up = await take(stream, "status")
        kinds = [m["kind"] for m in catch_up]
        assert kinds[:3] == ["header", "plan", "event"]
        assert kinds.count("measurement") == 3
        assert kinds.count("estimate") == 6
        plan = catch_up[1]
        assert len(plan["waypoints_enu_m"]) == 121  # the paper's survey
        assert plan["true_target_enu_m"] == [150.0, 150.0]
        primary = next(m for m in catch_up if m["kind"] == "estimate" and m["primary"])
        assert primary["ellipse_95"]["semi_major_m"] == pytest.approx(4.0 * 5.991464547 ** 0.5)
        assert primary["ellipse_95"]["major_bearing_deg"] == pytest.approx(90.0)
        assert catch_up[-1]["lines"] == 11
        t0 = time.monotonic()
        writer.write(measurement(3))
        live = await take(stream, "status")
        assert time.monotonic() - t0 < 0.25
        assert [m["kind"] for m in live] == ["measurement", "status"]
        assert live[0]["line"] == 12
        writer.close()
        await stream.aclose()


async def test_a_damaged_line_reaches_the_page_as_a_count(tmp_path: Path) -> None:
    path = tmp_path / "f.jsonl"
    write_log(path, 1).close()
    with path.open("a") as f:
        f.write("garbage\n")
    port = free_port()
    async with serve(path, "127.0.0.1", port):
        await asyncio.sleep(0.2)
        stream = messages(f"http://127.0.0.1:{port}")
        status = (await take(stream, "status"))[-1]
        await stream.aclose()
    assert (status["damaged"], status["damaged_lines"]) == (1, [6])


async def test_a_port_in_use_is_one_config_error(tmp_path: Path) -> None:
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        with pytest.raises(ConfigError, match=f"--serve: port {port} on 127.0.0.1 is in use"):
            async with serve(tmp_path / "f.jsonl", "127.0.0.1", port):
                pass


def test_serve_addresses() -> None:
    assert parse_serve("8000") == ("127.0.0.1", 8000)
    assert parse_serve("0.0.0.0:9000") == ("0.0.0.0", 9000)
    with pytest.raises(ConfigError, match="--serve: expected"):
        parse_serve("localhost:http")
    with pytest.raises(ConfigError, match="1 to 65535"):
        parse_serve("70000")


def test_a_page_that_falls_behind_is_dropped_and_publishing_never_waits(tmp_path: Path) -> None:
    hub = Hub(LogFollower(tmp_path / "f.jsonl"), client_queue=4)
    _, slow = hub.subscribe()
    _, keeping_up = hub.subscribe()
    hub.publish(["a"])
    assert keeping_up.queue.get_nowait() == "a"
    keeping_up.queue.get_nowait()  # the status
    hub.publish(["b", "c"])  # 1 + 1 + 2 + 1 messages for the slow page: over its 4
    assert hub.dropped == 1
    assert hub.clients == 1
    assert slow.queue.get_nowait() is None  # its stream ends
    assert hub.history == ["a", "b", "c"]


def _view_process(log: Path, port: int) -> subprocess.Popen[bytes]:
    return subprocess.Popen([sys.executable, "-m", "companion.cli", "view", str(log), "--serve",
                             f"127.0.0.1:{port}"], cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE)


async def _wait_served(port: int, proc: subprocess.Popen[bytes]) -> str:
    url = f"http://127.0.0.1:{port}"
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline:
        assert proc.poll() is None, proc.stderr.read() if proc.stderr else b""
        try:
            async with aiohttp.ClientSession() as s, s.get(url + "/") as r:
                if r.status == 200:
                    return url
        except aiohttp.ClientConnectionError:
            await asyncio.sleep(0.2)
    raise AssertionError("companion view did not serve")


async def test_companion_view_follows_a_log_another_process_appends(tmp_path: Path) -> None:
    path = tmp_path / "f.jsonl"
    write_log(path, 2).close()
    port = free_port()
    view = _view_process(path, port)
    writer_code = (
        "import sys, time; sys.path.insert(0, sys.argv[2]);"
        "from view_logs import measurement; from companion.fieldlog import Measurement;"
        "import json, dataclasses;"
        "f = open(sys.argv[1], 'a');"
        "[(f.write(json.dumps({'kind': 'measurement', **dataclasses.asdict(measurement(i))})"
        " + '\\n'), f.flush(), time.sleep(0.1)) for i in range(2, 7)]")
    try:
        url = await _wait_served(port, view)
        stream = messages(url)
        first = await take(stream, "status")
        assert sum(m["kind"] == "measurement" for m in first) == 2
        appender = await asyncio.create_subprocess_exec(
            sys.executable, "-c", writer_code, str(path), str(Path(__file__).parent), cwd=ROOT)
        seen: list[int] = []
        async with asyncio.timeout(15):
            async for m in stream:
                if m["kind"] == "measurement":
                    seen.append(m["waypoint_index"])
                if len(seen) == 5:
                    break
        assert seen == [2, 3, 4, 5, 6]
        assert await asyncio.wait_for(appender.wait(), 10) == 0
        await stream.aclose()
    finally:
        view.terminate()
        out, _ = view.communicate(timeout=10)
    # it says how to stop it, not to run itself again (what fly --serve says of afterwards)
    assert out.decode().splitlines()[0] == f"view: http://127.0.0.1:{port}/ (Ctrl-C to stop)"


def test_companion_view_refuses_a_missing_log(tmp_path: Path) -> None:
    proc = subprocess.run([sys.executable, "-m", "companion.cli", "view",
                           str(tmp_path / "none.jsonl")], cwd=ROOT, capture_output=True,
                          text=True, timeout=60)
    assert proc.returncode == 1
    assert proc.stderr.strip() == (f"FieldLogError: {tmp_path / 'none.jsonl'}: no such field "
                                   "log (companion fly writes them under out/flights/)")


def test_fly_with_a_port_in_use_stops_before_the_flight(tmp_path: Path) -> None:
    log = tmp_path / "f.jsonl"
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        proc = subprocess.run([sys.executable, "-m", "companion.cli", "fly",
                               "missions/paper.yaml", "--sitl-stub", "--serve",
                               f"127.0.0.1:{port}", "--log", str(log)], cwd=ROOT,
                              capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert proc.stderr.strip() == (f"ConfigError: --serve: port {port} on 127.0.0.1 is in use; "
                                   "choose another: --serve HOST:PORT")
    assert not log.exists()  # no flight began
