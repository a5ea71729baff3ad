"""The browser tests' shared parts: Debian's chromium driven by Playwright (it cannot download
its own browsers here), the skip when none can be had, and opening a page that a companion
process is about to serve."""

from __future__ import annotations

import asyncio
import shutil
import socket
from collections.abc import Callable
from typing import Any

import pytest

CHROMIUM = shutil.which("chromium")
try:
    from playwright.async_api import Browser, Page, async_playwright
except ImportError:  # the test extra installs it
    async_playwright = None  # type: ignore[assignment]

needs_browser = pytest.mark.skipif(
    CHROMIUM is None or async_playwright is None,
    reason="NO BROWSER: the live page's browser tests need Debian's chromium "
           "(apt-get install chromium; .ci/run does) and playwright (the test extra)")


def free_port() -> int:
    """A TCP port free on 127.0.0.1 now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


async def launch(p: Any) -> Browser:
    """Headless chromium (no sandbox: CI runs as root)."""
    return await p.chromium.launch(executable_path=CHROMIUM, headless=True,
                                   args=["--no-sandbox"])


async def open_page(browser: Browser, url: str, alive: Callable[[], bool],
                    errors: list[str], tries: int = 300) -> Page:
    """A 1280 x 760 page at ``url``, retried every 0.2 s while the serving process is
    ``alive()`` (it starts, numba warm-up first, before it serves); the page's script errors
    are appended to ``errors``."""
    page = await browser.new_page(viewport={"width": 1280, "height": 760})
    page.on("pageerror", lambda e: errors.append(str(e)))
    for _ in range(tries):
        assert alive(), "the companion ended before serving"
        try:
            await page.goto(url)
            return page
        except Exception:  # playwright's net::ERR_CONNECTION_REFUSED
            await asyncio.sleep(0.2)
    raise AssertionError(f"{url} was not served")
