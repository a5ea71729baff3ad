"""Record-written-to-page-updated latency of the live view, measured in a real browser during a
`companion fly --sitl-stub --speedup 20 --serve` flight of the paper survey: for every
measurement record, the time from its ``t_utc`` (stamped as the record is built, just before it
is written and fsynced) to the moment the page had drawn it (``Date.now()`` after the render that
applied it, ``window.viewStats``); the same machine's clock. Needs chromium and playwright (the
test extra).

    python benchmarks/view_latency.py [--speedup 20] [--smoke]
"""

from __future__ import annotations

import argparse
import asyncio
import os
import shutil
import socket
import subprocess
import sys
import tempfile
from datetime import datetime
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


async def main(speedup: float, mission: str) -> None:
    from playwright.async_api import async_playwright

    chromium = shutil.which("chromium")
    if chromium is None:
        sys.exit("view_latency: no chromium on PATH (apt-get install chromium)")
    port = _free_port()
    with tempfile.TemporaryDirectory() as tmp:
        fly = await asyncio.create_subprocess_exec(
            sys.executable, "-m", "companion.cli", "fly", mission, "--sitl-stub", "--speedup",
            f"{speedup:g}", "--serve", f"127.0.0.1:{port}", "--log", f"{tmp}/f.jsonl",
            cwd=REPO, env={**os.environ, "PYTHONPATH": str(REPO)},
            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        async with async_playwright() as p:
            browser = await p.chromium.launch(executable_path=chromium, headless=True,
                                              args=["--no-sandbox"])
            page = await browser.new_page()
            while True:
                if fly.returncode is not None:
                    sys.exit("view_latency: the flight ended before serving")
                try:
                    await page.goto(f"http://127.0.0.1:{port}/")
                    break
                except Exception:  # playwright's net::ERR_CONNECTION_REFUSED: not up yet
                    await asyncio.sleep(0.2)
            _, stderr = await fly.communicate()
            applied = await page.evaluate("window.viewStats.applied")
            await browser.close()
        if fly.returncode:
            sys.exit(f"view_latency: the flight failed (exit {fly.returncode}): "
                     f"{stderr.decode().strip()}")
    ms = np.array([a["applied_ms"] - 1e3 * datetime.fromisoformat(a["t_utc"]).timestamp()
                   for a in applied])
    print(f"{len(ms)} measurements at speedup {speedup:g} ({Path(mission).name}): record "
          f"written to page updated median {np.median(ms):.0f} ms, p99 "
          f"{np.percentile(ms, 99):.0f} ms, max {ms.max():.0f} ms")


if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("--speedup", type=float, default=20.0)
    ap.add_argument("--smoke", action="store_true",
                    help="the same flight at 50x (checks the script runs; the latency at "
                         "that speed is not the figure to quote)")
    args = ap.parse_args()
    asyncio.run(main(50.0 if args.smoke else args.speedup, "missions/paper.yaml"))
