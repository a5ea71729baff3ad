"""The live page in a real headless browser (Debian's chromium driven by Playwright) during a
real ``companion fly --sitl-stub --serve`` flight: the estimate marker and its 95 % ellipse
appear and move, the measurement count shown agrees with the log, a reload mid-flight catches
up, and a screenshot is saved under out/ (a CI artifact; docs/images/view.png is a copy)."""

from __future__ import annotations

import asyncio
import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest
from browser_page import Page, async_playwright, free_port, launch, needs_browser, open_page

pytestmark = pytest.mark.sitl

REPO = Path(__file__).resolve().parents[2]


def _logged_measurements(log: Path) -> int:
    """Complete measurement lines in the log now."""
    if not log.exists():
        return 0
    text = log.read_text(encoding="utf-8")
    return sum('"kind":"measurement"' in line for line in text.split("\n")[:-1])


async def _shown(page: Page) -> int:
    return int(await page.text_content("#count-measurements") or "0")


async def _count_agrees(page: Page, log: Path) -> int:
    """The count shown lies between the log's before and after reading it."""
    before = _logged_measurements(log)
    shown = await _shown(page)
    after = _logged_measurements(log)
    assert before - 1 <= shown <= after  # one record may be on its way (within 250 ms)
    return shown


async def _marker(page: Page) -> tuple[float, float]:
    marker = page.locator("#estimate-marker")
    return (float(await marker.get_attribute("cx") or "nan"),
            float(await marker.get_attribute("cy") or "nan"))


async def _vehicle_agrees(page: Page, log: Path) -> None:
    """The vehicle marker points along a heading the log's vehicle records gave, and the
    facts show its flight mode, speed, battery and link."""
    logged = {f"{r['heading_deg']:.1f}" for r in _vehicle_records(log)
              if r["heading_deg"] is not None}
    assert await page.get_attribute("#vehicle", "data-heading") in logged
    state = await page.text_content("#vehicle-state") or ""
    assert re.search(r"heading \d{3}, \d+\.\d m/s, MISSION$", state), state
    assert re.fullmatch(r"\d+ %", await page.text_content("#battery") or "")
    assert await page.text_content("#link") == "ok"


def _vehicle_records(log: Path) -> list[dict[str, object]]:
    lines = log.read_text(encoding="utf-8").split("\n")[:-1]
    return [json.loads(line) for line in lines if '"kind":"vehicle"' in line]


@needs_browser
async def test_the_live_page_follows_a_stub_flight(tmp_path: Path) -> None:
    assert async_playwright is not None
    port = free_port()
    log = tmp_path / "flight.jsonl"
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    fly = await asyncio.create_subprocess_exec(
        sys.executable, "-m", "companion.cli", "fly", "missions/paper.yaml", "--sitl-stub",
        "--speedup", "20", "--serve", f"127.0.0.1:{port}", "--log", str(log),
        cwd=REPO, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        async with async_playwright() as p:
            browser = await launch(p)
            errors: list[str] = []
            page = await open_page(browser, f"http://127.0.0.1:{port}/",
                                   lambda: fly.returncode is None, errors)
            await page.wait_for_selector("#estimate-marker", state="attached", timeout=120_000)
            await page.wait_for_selector("#estimate-ellipse", state="attached", timeout=60_000)
            first = await _marker(page)
            shown = await _count_agrees(page, log)
            await page.wait_for_function(
                f"Number(document.getElementById('count-measurements').textContent) > {shown}"
                " + 10", timeout=120_000)
            moved = await _marker(page)
            assert moved != first
            await _count_agrees(page, log)
            await page.reload()  # mid-flight: the page catches up with the whole log
            await page.wait_for_selector("#estimate-marker", state="attached", timeout=30_000)
            caught_up = await _count_agrees(page, log)
            assert caught_up > shown + 10
            assert await page.text_content("#damaged") == "0"
            count, circles = await page.evaluate(
                "[Number(document.getElementById('count-measurements').textContent),"
                " document.querySelectorAll('circle.reading').length]")
            assert circles == count  # one circle per measurement, drawn together
            await _vehicle_agrees(page, log)
            (REPO / "out").mkdir(exist_ok=True)
            await page.screenshot(path=str(REPO / "out" / "view.png"))
            assert errors == []
            await browser.close()
        _, stderr = await asyncio.wait_for(fly.communicate(), 300)
        assert fly.returncode == 0, stderr.decode()
    finally:
        if fly.returncode is None:
            fly.terminate()
            await fly.wait()
