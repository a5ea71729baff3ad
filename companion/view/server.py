"""The live web view's server: one read-only page fed from the field log over Server-Sent Events.

:class:`Hub` follows the log (:class:`~companion.view.follower.LogFollower`) and fans every
message out to the open pages: each page gets one bounded queue; a page that falls
``CLIENT_QUEUE`` messages behind (a slow or vanished browser) is dropped and logged, so the
flight never waits on it. A page that connects mid-flight first receives every message so far
(the catch-up), then the live ones, on the same stream. The history is kept in memory (a
20,000-row log is a few MB).

The server answers GET only: the page, its static assets (package data, no internet),
``/config.json`` (the tile URL template, ``--tiles``, or null) and ``/events``; nothing it
serves can command the vehicle. The page fetches map tiles itself, from the template's server,
only when the user named one. aiohttp serves it: one library that is
both the HTTP server and the event loop's citizen (no separate ASGI server to run), with
streaming responses for SSE.
"""

from __future__ import annotations

import asyncio
import contextlib
import errno
import logging
from collections.abc import AsyncIterator
from importlib import resources
from pathlib import Path

from aiohttp import web

from companion.errors import ConfigError
from companion.view.follower import LogFollower
from companion.view.messages import encode, line_messages, status_message

log = logging.getLogger(__name__)

DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 8765
CLIENT_QUEUE = 5000
"""Messages a page may fall behind before it is dropped (the catch-up is not counted)."""
KEEPALIVE_S = 15.0
"""Seconds of silence after which the stream sends an SSE comment (proxies, dead peers)."""
STATIC = resources.files("companion.view") / "static"


class _Client:
    """One open page: its queue of encoded messages; None in the queue ends its stream."""

    def __init__(self, size: int) -> None:
        self.queue: asyncio.Queue[str | None] = asyncio.Queue(size)


class Hub:
    """Follows one log and fans its messages out to every open page."""

    def __init__(self, follower: LogFollower, client_queue: int = CLIENT_QUEUE) -> None:
        self.follower = follower
        self.history: list[str] = []
        self.status = encode(status_message(follower.state, str(follower.path)))
        self._clients: set[_Client] = set()
        self._client_queue = client_queue
        self.dropped = 0

    async def run(self) -> None:
        """Follow the log until cancelled, publishing each batch and the status after it."""
        async for batch in self.follower.follow():
            self.publish([encode(m) for line in batch for m in line_messages(line)])

    def publish(self, messages: list[str]) -> None:
        """Append messages to the history and queue them, with the new status, to every page;
        never waits."""
        self.history.extend(messages)
        self.status = encode(status_message(self.follower.state, str(self.follower.path)))
        for client in list(self._clients):
            try:
                for m in (*messages, self.status):
                    client.queue.put_nowait(m)
            except asyncio.QueueFull:
                self._drop(client)

    def _drop(self, client: _Client) -> None:
        self._clients.discard(client)
        self.dropped += 1
        while not client.queue.empty():
            client.queue.get_nowait()
        client.queue.put_nowait(None)
        log.warning("view: dropped a page %d messages behind (a slow or vanished browser)",
                    self._client_queue)

    def subscribe(self) -> tuple[list[str], _Client]:
        """The catch-up (every message so far and the status) and the queue of what follows;
        taken together, with no await between, so no message is lost or repeated."""
        client = _Client(self._client_queue)
        self._clients.add(client)
        return [*self.history, self.status], client

    def unsubscribe(self, client: _Client) -> None:
        self._clients.discard(client)

    @property
    def clients(self) -> int:
        """Pages connected now."""
        return len(self._clients)


def make_app(hub: Hub, tiles: str | None = None) -> web.Application:
    """The read-only application: ``/`` (the page), ``/static/...``, ``/config.json`` and
    ``/events`` (SSE)."""
    app = web.Application()
    page = (STATIC / "index.html").read_text(encoding="utf-8")

    async def root(_request: web.Request) -> web.Response:
        return web.Response(text=page, content_type="text/html")

    async def config(_request: web.Request) -> web.Response:
        return web.json_response({"tiles": tiles})

    async def events(request: web.Request) -> web.StreamResponse:
        response = web.StreamResponse(headers={"Content-Type": "text/event-stream",
                                               "Cache-Control": "no-cache"})
        await response.prepare(request)
        catch_up, client = hub.subscribe()
        try:
            await response.write("".join(f"data: {m}\n\n" for m in catch_up).encode())
            while True:
                try:
                    async with asyncio.timeout(KEEPALIVE_S):
                        message = await client.queue.get()
                except TimeoutError:
                    await response.write(b": keepalive\n\n")
                    continue
                if message is None:
                    break
                parts = [message]
                while not client.queue.empty() and (m := client.queue.get_nowait()) is not None:
                    parts.append(m)
                await response.write("".join(f"data: {m}\n\n" for m in parts).encode())
        except (ConnectionResetError, asyncio.CancelledError):
            pass
        finally:
            hub.unsubscribe(client)
        return response

    app.router.add_get("/", root)
    app.router.add_get("/config.json", config)
    app.router.add_get("/events", events)
    app.router.add_static("/static/", Path(str(STATIC)))
    return app


def parse_serve(text: str) -> tuple[str, int]:
    """``[HOST:]PORT`` as (host, port); the host defaults to loopback."""
    host, _, port_text = text.rpartition(":")
    try:
        port = int(port_text)
    except ValueError:
        raise ConfigError("--serve", f"expected [HOST:]PORT, e.g. 127.0.0.1:{DEFAULT_PORT}, "
                                     f"got {text!r}") from None
    if not 0 < port < 65536:
        raise ConfigError("--serve", f"port must be 1 to 65535, got {port}")
    return host.strip("[]") or DEFAULT_HOST, port


TILE_EXAMPLE = "https://tile.openstreetmap.org/{z}/{x}/{y}.png"


def parse_tiles(text: str) -> str:
    """A slippy-map tile URL template (http or https, with ``{z}``, ``{x}`` and ``{y}``:
    Web Mercator XYZ tiles, as OpenStreetMap and most tile servers serve them)."""
    missing = [k for k in ("{z}", "{x}", "{y}") if k not in text]
    if not text.startswith(("http://", "https://")) or missing:
        why = (f"lacks {', '.join(missing)}" if missing else "is not an http(s) URL")
        raise ConfigError("--tiles", f"expected a tile URL template with {{z}}, {{x}} and {{y}}, "
                                     f"e.g. {TILE_EXAMPLE}; {text!r} {why}")
    return text


def exposed(host: str) -> bool:
    """The page can be reached from other machines (any host but loopback)."""
    return host not in ("127.0.0.1", "localhost", "::1")


@contextlib.asynccontextmanager
async def serve(log_path: str | Path, host: str = DEFAULT_HOST,
                port: int = DEFAULT_PORT, tiles: str | None = None) -> AsyncIterator[Hub]:
    """Serve the page of ``log_path`` on ``host:port`` while the block runs; the log may not
    exist yet; ``tiles`` the page's tile URL template (:func:`parse_tiles`), or None for none.
    A port that cannot be bound is one ConfigError, before the block starts."""
    hub = Hub(LogFollower(log_path))
    runner = web.AppRunner(make_app(hub, tiles), handle_signals=False,
                           shutdown_timeout=1.0)
    await runner.setup()
    try:
        site = web.TCPSite(runner, host, port)
        try:
            await site.start()
        except OSError as e:
            why = ("is in use" if e.errno == errno.EADDRINUSE
                   else f"cannot be bound ({e.strerror})")
            raise ConfigError("--serve", f"port {port} on {host} {why}; choose another: "
                                         "--serve HOST:PORT") from None
        task = asyncio.create_task(hub.run(), name="view-hub")
        try:
            yield hub
        finally:
            task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await task
    finally:
        await runner.cleanup()
