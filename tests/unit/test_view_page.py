"""The live page in a real headless browser on a log with continuous sampling: every kept
reading is a dot coloured on the readings' scale, drawn as the log grows and recoloured when a
new strongest reading arrives; the vehicle's status records give its marker and facts."""

from __future__ import annotations

from pathlib import Path

from browser_page import async_playwright, free_port, launch, needs_browser, open_page
from view_logs import estimate, vehicle, write_log

from companion.fieldlog import Event, FieldLogWriter, Reading
from companion.result import mgrs_reference
from companion.view.server import serve

YELLOW, DARK = "rgb(253,231,37)", "rgb(68,1,84)"


def _reading(i: int, rssi_dbm: float | None, kept: bool = True) -> Reading:
    return Reading(t_mono_s=10.0 + 0.03 * i, lat_deg=35.7275, lon_deg=-78.696, alt_rel_m=20.0,
                   east_m=0.3 * i, north_m=10.0, up_m=20.0, rssi_dbm=rssi_dbm,
                   range_m=None if rssi_dbm is None else 100.0, position_age_s=0.01,
                   flight_distance_m=0.3 * i, kept=kept)


def _write_readings(writer: FieldLogWriter, start: int, values: list[float | None]) -> None:
    for i, v in enumerate(values, start=start):
        writer.write(_reading(i, v, kept=v is not None and v > -95.0))


async def _fills(page: object) -> list[str]:
    return await page.evaluate(  # type: ignore[attr-defined, no-any-return]
        "[...document.querySelectorAll('circle.sample')].map((c) => c.getAttribute('fill'))")


@needs_browser
async def test_readings_are_drawn_and_recoloured_as_the_log_grows(tmp_path: Path) -> None:
    assert async_playwright is not None
    path = tmp_path / "f.jsonl"
    writer = write_log(path, 1)
    writer.write(vehicle(0))
    # -99 is below -95: logged, not kept (the quality gate's stand-in); None: lost
    _write_readings(writer, 0, [-80.0, -70.0, None, -99.0, -60.0, -75.0])
    writer.write(vehicle(1))
    port = free_port()
    errors: list[str] = []
    async with serve(path, "127.0.0.1", port), async_playwright() as p:
        browser = await launch(p)
        page = await open_page(browser, f"http://127.0.0.1:{port}/", lambda: True, errors)
        await page.wait_for_function(
            "document.querySelectorAll('circle.sample').length === 4", timeout=10_000)
        fills = await _fills(page)  # the kept: -80, -70, -60, -75
        assert (fills[0], fills[2]) == (DARK, YELLOW)  # the weakest and the strongest
        assert fills[1] not in (YELLOW, DARK)
        assert await page.text_content("#count-readings") == "6"
        # the vehicle: its last status record, heading 010 at 10 m/s
        assert await page.get_attribute("#vehicle", "data-heading") == "10.0"
        assert await page.text_content("#vehicle-state") == \
            "(0, 5) m, 20 m up, heading 010, 10.0 m/s, MISSION"
        assert await page.text_content("#battery") == "86 %"
        # the log grows: a new strongest reading; the earlier strongest is no longer yellow
        _write_readings(writer, 6, [-50.0, -65.0])
        await page.wait_for_function(
            "document.querySelectorAll('circle.sample').length === 6", timeout=10_000)
        fills = await _fills(page)
        assert fills[4] == YELLOW
        assert fills[2] not in (YELLOW, DARK)
        assert fills[0] == DARK
        assert "6 readings (small)" in (await page.text_content("#legend") or "")
        await browser.close()
    writer.close()
    assert errors == []


@needs_browser
async def test_the_legend_mgrs_and_a_finished_log_whose_server_stops(tmp_path: Path) -> None:
    """A waypoint log (no readings row), its symbols named in the legend, the estimate's MGRS,
    the chart's labels without exponents, "finished" once the survey is complete, and the final
    picture held with "the server has stopped" when the server goes (fly --serve's end)."""
    path = tmp_path / "f.jsonl"
    writer = write_log(path, 4)
    writer.write(Event(name="survey_complete", t_mono_s=20.0, t_utc="x",
                       detail={"measurements": 4, "search": "lawnmower"}))
    writer.close()
    port = free_port()
    errors: list[str] = []
    async with async_playwright() as p:
        browser = await launch(p)
        async with serve(path, "127.0.0.1", port):
            page = await open_page(browser, f"http://127.0.0.1:{port}/", lambda: True, errors)
            await page.wait_for_function(
                "document.getElementById('connection').textContent === 'finished'",
                timeout=10_000)
            shown = await page.eval_on_selector_all(
                "#legend-symbols [data-legend]", "(els) => els.map((e) => e.dataset.legend)")
            assert shown == ["survey", "plan", "track", "reading", "vehicle", "estimate",
                             "truth"]  # no search pattern, other strategies not shown
            assert "95 % ellipse" in (await page.text_content("#legend-symbols") or "")
            last = estimate(3)
            assert await page.text_content("#mgrs") == mgrs_reference(last.lat_deg,
                                                                       last.lon_deg)
            assert await page.is_hidden("#row-readings")  # one reading per waypoint
            labels = await page.eval_on_selector_all("#chart text",
                                                     "(els) => els.map((e) => e.textContent)")
            assert "125 m" in labels  # 10 x the 12.5 m radius: was "1.3e+2 m"
            assert not any("e+" in t or "e-" in t for t in labels)
        # the server is gone: the page keeps the picture and says so
        await page.wait_for_function(
            "document.getElementById('connection').textContent.includes('server has stopped')",
            timeout=10_000)
        assert await page.locator("#estimate-marker").count() == 1
        assert await page.text_content("#count-measurements") == "4"
        await browser.close()
    assert errors == []
