"""``--tiles URL``: the page draws Web Mercator tiles from a tile server under its map, placed
in the mission's ENU frame, and a tile that fails is dropped and counted. A real tile server
(aiohttp on 127.0.0.1) and a real headless browser (Debian's chromium driven by Playwright)."""

from __future__ import annotations

import asyncio
import math
import struct
import subprocess
import sys
import zlib
from pathlib import Path

import pytest
from aiohttp import web
from browser_page import async_playwright, free_port, launch, needs_browser, open_page
from view_logs import ORIGIN, ROOT, write_log

from companion.config import load_mission
from companion.errors import ConfigError
from companion.geo import GeoOrigin, enu_to_wgs84
from companion.mission import area_corners_enu_m
from companion.view.server import parse_tiles


def _png() -> bytes:
    """A 1 x 1 grey PNG."""
    def chunk(kind: bytes, data: bytes) -> bytes:
        return (struct.pack(">I", len(data)) + kind + data
                + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF))
    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", 1, 1, 8, 0, 0, 0, 0))
            + chunk(b"IDAT", zlib.compress(b"\x00\x80")) + chunk(b"IEND", b""))


def _tile(lat_deg: float, lon_deg: float, z: int) -> tuple[int, int]:
    """The Web Mercator tile (x, y) holding a WGS84 point at zoom z."""
    n = 2 ** z
    lat = math.radians(lat_deg)
    return (int((lon_deg + 180) / 360 * n),
            int((1 - math.log(math.tan(lat) + 1 / math.cos(lat)) / math.pi) / 2 * n))


@needs_browser
async def test_tiles_are_drawn_under_the_map_where_they_belong(tmp_path: Path) -> None:
    assert async_playwright is not None
    log = tmp_path / "f.jsonl"
    write_log(log, 3).close()
    origin = GeoOrigin(**ORIGIN)
    corners = area_corners_enu_m(load_mission(ROOT / "missions" / "paper.yaml").survey.area())
    lat_c, lon_c, _ = (float(v) for v in enu_to_wgs84([*corners.mean(axis=0), 0.0], origin))
    requested: list[str] = []
    png = _png()

    def centre_tile(z: int) -> str:
        return "{}/{}/{}".format(z, *_tile(lat_c, lon_c, z))

    async def tile(request: web.Request) -> web.Response:
        z, x, y = (request.match_info[k] for k in ("z", "x", "y"))
        requested.append(f"{z}/{x}/{y}")
        if requested[-1] == centre_tile(int(z)):  # it always fails: dropped, counted, no harm
            return web.Response(status=404)
        return web.Response(body=png, content_type="image/png")

    app = web.Application()
    app.router.add_get("/{z}/{x}/{y}.png", tile)
    runner = web.AppRunner(app)
    await runner.setup()
    tile_port, page_port = free_port(), free_port()
    await web.TCPSite(runner, "127.0.0.1", tile_port).start()
    view = await asyncio.create_subprocess_exec(
        sys.executable, "-m", "companion.cli", "view", str(log), "--serve",
        f"127.0.0.1:{page_port}", "--tiles",
        f"http://127.0.0.1:{tile_port}/{{z}}/{{x}}/{{y}}.png",
        cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        async with async_playwright() as p:
            browser = await launch(p)
            errors: list[str] = []
            page = await open_page(browser, f"http://127.0.0.1:{page_port}/",
                                   lambda: view.returncode is None, errors)
            await page.wait_for_function(
                "document.getElementById('tile-credit').textContent.includes('failed to load')",
                timeout=60_000)
            tiles, before = None, []
            for _ in range(150):  # until the tiles drawn stay the same for half a second
                await asyncio.sleep(0.5)
                tiles = await page.evaluate(
                    "[...document.querySelectorAll('image.tile')].map((t) => [t.dataset.tile,"
                    " ...['x', 'y', 'width', 'height'].map((k) => Number(t.getAttribute(k)))])")
                if tiles and tiles == before:
                    break
                before = tiles
            await browser.close()
        assert errors == []
    finally:
        view.terminate()
        await asyncio.wait_for(view.communicate(), 10)
        await runner.cleanup()
    assert tiles
    drawn = {t[0]: t[1:] for t in tiles}
    (z,) = {int(key.split("/")[0]) for key in drawn}
    assert 15 <= z <= 19  # about one tile pixel per screen pixel for a 300 m survey
    assert centre_tile(z) in requested
    assert centre_tile(z) not in drawn  # the failed one is dropped
    assert set(drawn) <= set(requested)
    spans = {}
    for east, north in corners.tolist():
        lat, lon, _ = enu_to_wgs84([east, north, 0.0], origin)
        spans[(east, north)] = _tile(float(lat), float(lon), z)
    xs, ys = [x for x, _ in spans.values()], [y for _, y in spans.values()]
    survey = {f"{z}/{x}/{y}" for x in range(min(xs), max(xs) + 1)
              for y in range(min(ys), max(ys) + 1)}
    assert survey - {centre_tile(z)} <= set(drawn)  # every tile under the survey is drawn
    for (east, north), (x, y) in spans.items():  # each where its corner is, in ENU metres
        key = f"{z}/{x}/{y}"
        if key in drawn:
            left, top, width, height = drawn[key]
            assert left - 0.5 <= east <= left + width + 0.5
            assert top - 0.5 <= -north <= top + height + 0.5


def test_a_bad_tile_template_is_one_line() -> None:
    assert parse_tiles("https://t.example/{z}/{x}/{y}.png") == "https://t.example/{z}/{x}/{y}.png"
    with pytest.raises(ConfigError, match=r"--tiles: expected a tile URL template .* lacks \{y\}"):
        parse_tiles("https://t.example/{z}/{x}.png")
    with pytest.raises(ConfigError, match="is not an http"):
        parse_tiles("tiles/{z}/{x}/{y}.png")


def test_fly_tiles_need_serve(tmp_path: Path) -> None:
    proc = subprocess.run([sys.executable, "-m", "companion.cli", "fly", "missions/paper.yaml",
                           "--sitl-stub", "--tiles", "https://t.example/{z}/{x}/{y}.png",
                           "--log", str(tmp_path / "f.jsonl")],
                          cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert proc.stderr.strip() == ("ConfigError: --tiles: only with --serve (the tiles are "
                                   "drawn on the page)")
