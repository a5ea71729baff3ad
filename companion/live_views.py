"""The views that run alongside a flight (``fly --serve``, ``fly --cot``): both follow the
field log the flight writes, so the flight loop knows nothing of them (docs/view.md)."""

from __future__ import annotations

import asyncio
import contextlib
from collections.abc import AsyncIterator, Callable
from pathlib import Path

from companion.cot import CotTarget, run_cot
from companion.view.server import exposed, serve


@contextlib.asynccontextmanager
async def live_views(log_path: Path, *, serve_at: tuple[str, int] | None,
                     cot: CotTarget | None, uid: str, tiles: str | None = None,
                     flight: bool = True,
                     console: Callable[[str], None] = print) -> AsyncIterator[None]:
    """Run the page server (with the tile URL template ``tiles``, if any) and the CoT feed the
    options ask for while the block runs (``flight``: beside a flight, whose end ends the page;
    else ``companion view``'s, until Ctrl-C). The server binds before the block starts (a port
    in use is a ConfigError before the flight)."""
    async with contextlib.AsyncExitStack() as stack:
        if serve_at is not None:
            host, port = serve_at
            await stack.enter_async_context(serve(log_path, host, port, tiles))
            shown = f"[{host}]" if ":" in host else host
            console(f"view: http://{shown}:{port}/ " + (
                f"(while the flight runs; afterwards: companion view {log_path})" if flight
                else "(Ctrl-C to stop)"))
            if exposed(host):
                console(f"warning: --serve {host}:{port} shows the flight to every machine "
                        "that can reach this one (read-only, no authentication)")
        if cot is not None:
            task = asyncio.create_task(run_cot(log_path, cot, uid), name="cot-feed")
            stack.push_async_callback(_cancel, task)
            console(f"cot: {cot.scheme}://{cot.host}:{cot.port}")
        yield


async def _cancel(task: asyncio.Task[None]) -> None:
    task.cancel()
    with contextlib.suppress(asyncio.CancelledError):
        await task
