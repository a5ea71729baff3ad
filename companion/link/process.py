"""Run the signing relay (companion.link.relay) as a child process for ``companion fly``.

::

    async with SigningRelay(vehicle_url, key_file, require_signed=True) as relay:
        ... MAVSDK connects to relay.url ...
        await relay.report(event)   # link_rejected events, until cancelled

The key stays in its file: the child reads it (never on a command line, which any local user
can list). A relay that cannot start (a bad URL, an unreadable key, a port in use) gives its
reason as the error. The child runs in a process group of its own, so a Ctrl-C at the terminal
reaches the companion only, which stops the relay (SIGTERM) after the flight has logged its
end: the link stays up until then, and a relay stopped while it starts ends silently.
"""

from __future__ import annotations

import asyncio
import json
import signal
import sys
from collections.abc import Callable
from pathlib import Path
from types import TracebackType
from typing import Any

from companion.errors import ConfigError, VehicleError

START_TIMEOUT_S = 20.0
STOP_TIMEOUT_S = 5.0


class SigningRelay:
    """The relay child process between MAVSDK (``url``) and the vehicle (``vehicle_url``)."""

    def __init__(self, vehicle_url: str, key_file: str | Path, *, require_signed: bool = False,
                 link_id: int = 0) -> None:
        self.vehicle_url, self.key_file = vehicle_url, Path(key_file)
        self.require_signed, self.link_id = require_signed, link_id
        self.url = ""
        """Where MAVSDK connects (``udpout://127.0.0.1:PORT``), once started."""
        self.ready: dict[str, Any] = {}
        self.stopped: dict[str, Any] | None = None
        self._args = [sys.executable, "-m", "companion.link.relay", "--vehicle", vehicle_url,
                      "--key-file", str(key_file),
                      "--link-id", str(link_id)] + (["--require-signed"] if require_signed
                                                    else [])
        self._proc: asyncio.subprocess.Process | None = None

    async def __aenter__(self) -> SigningRelay:
        self._proc = await asyncio.create_subprocess_exec(
            *self._args, stdin=asyncio.subprocess.DEVNULL, stdout=asyncio.subprocess.PIPE,
            process_group=0)
        try:
            first = await self._line(START_TIMEOUT_S)
        except BaseException:  # no ready line in time, or the companion stopped meanwhile
            await self._stop()
            raise
        if first is None or first.get("kind") != "ready":
            await self._stop()
            reason = (first or {}).get("error", "it exited before it was ready")
            raise ConfigError("--signing-key", f"the signing relay did not start: {reason}")
        self.ready = first
        self.url = f"udpout://127.0.0.1:{first['gcs_side_port']}"
        return self

    def describe(self) -> str:
        """The console line saying the link is signed, with what and how strictly."""
        unsigned = ("refused (--require-signed)" if self.require_signed
                    else "accepted (--require-signed refuses them)")
        return (f"link to {self.vehicle_url} signed (MAVLink 2) with the key in {self.key_file}, "
                f"link id {self.link_id}; unsigned frames from the vehicle {unsigned}")

    async def _line(self, timeout_s: float | None = None) -> dict[str, Any] | None:
        """The relay's next record, None at its end."""
        assert self._proc is not None
        assert self._proc.stdout is not None
        async with asyncio.timeout(timeout_s):
            raw = await self._proc.stdout.readline()
        return json.loads(raw) if raw else None

    async def report(self, event: Callable[..., None]) -> None:
        """Log ``link_signed`` (the relay's settings), then forward every ``link_rejected``
        record to ``event(name, **detail)`` until cancelled; a relay that exits meanwhile is a
        VehicleError (the link is gone)."""
        event("link_signed", vehicle_url=self.vehicle_url, require_signed=self.require_signed,
              link_id=self.link_id)
        while True:
            record = await self._line()
            if record is None:
                code = await self._wait()
                raise VehicleError(f"the signing relay exited (code {code}); the vehicle has no "
                                   "link and keeps its own failsafe behaviour")
            kind = record.pop("kind", None)
            if kind == "link_rejected":
                event("link_rejected", **record)
            elif kind == "stopped":
                self.stopped = record

    async def _wait(self) -> int:
        assert self._proc is not None
        return await self._proc.wait()

    async def _stop(self) -> None:
        proc = self._proc
        if proc is None or proc.returncode is not None:
            return
        proc.send_signal(signal.SIGTERM)  # at once and silent while it starts, else cleanly
        try:
            async with asyncio.timeout(STOP_TIMEOUT_S):
                while (record := await self._line()) is not None:
                    if record.get("kind") == "stopped":
                        self.stopped = record
                await proc.wait()
        except TimeoutError:
            proc.kill()
            await proc.wait()

    async def __aexit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                        tb: TracebackType | None) -> None:
        await self._stop()
