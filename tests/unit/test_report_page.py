"""analyze's report in chromium, as a reader sees it: the result at the top, then the log's
map; the table of every strategy x reference folded away until asked for."""

from __future__ import annotations

from pathlib import Path

from browser_page import async_playwright, launch, needs_browser
from test_analysis import write_synthetic_log

from companion.analysis.pipeline import analyze_logs


@needs_browser
async def test_the_result_and_the_map_come_first_the_table_folded(tmp_path: Path) -> None:
    log = write_synthetic_log(tmp_path / "flight.jsonl")
    result = analyze_logs([log], tmp_path / "out")
    assert result.report is not None
    async with async_playwright() as p:
        browser = await launch(p)
        page = await browser.new_page(viewport={"width": 1280, "height": 760})
        await page.goto(result.report.as_uri())
        verdict = page.locator("#result pre.result").first
        assert await verdict.is_visible()
        assert "Emitter:" in await verdict.inner_text()
        first_figure = page.locator(".log img").first
        assert "map" in (await first_figure.get_attribute("alt") or "")
        assert (await verdict.bounding_box())["y"] < (await first_figure.bounding_box())["y"]
        table = page.locator("#strategies table")
        assert not await table.is_visible()  # folded
        await page.locator("#strategies summary").click()
        assert await table.is_visible()
        assert await page.locator("#strategies tr.primary").count() == 1
        await browser.close()
