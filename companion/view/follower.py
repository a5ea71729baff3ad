"""Follow a field log as it grows (``tail -f``): every complete line once, in order.

The one source of the live views (the web page, Cursor-on-Target): they read what the flight
wrote, never the flight loop's state (docs/view.md). A line is taken only once its newline is
written, so a line the writer is still writing (or a last line cut short by a crash) waits; a
complete line that is not a record (``fieldlog.parse_line``) is skipped and counted, as the
reader does. A log that does not exist yet (``fly --serve`` starts the view before the flight
opens its log) is waited for.

The file is polled every ``poll_s`` seconds: the standard library has no portable
file-change notification, and a read of the bytes appended since the last poll costs
microseconds; 50 ms keeps a record on the page well within the 250 ms the view promises.
"""

from __future__ import annotations

import asyncio
import json
import os
from collections.abc import AsyncIterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from companion.fieldlog import parse_fields

POLL_S = 0.05
"""Seconds between two looks at the file for appended bytes."""
CHUNK_BYTES = 1 << 20
"""Most bytes read in one go (a finished 20,000-row log is read in a few of them)."""


@dataclass(frozen=True)
class Line:
    """One complete, well-formed line: its 1-based number in the file, its ``kind`` and its
    JSON fields (``kind`` included) as written."""

    number: int
    kind: str
    data: dict[str, Any]


@dataclass
class FollowState:
    """What the follower has seen: complete lines read, damaged ones (numbers), and whether an
    unterminated last line is waiting for its newline."""

    lines: int = 0
    damaged: list[int] = field(default_factory=list)
    partial: bool = False
    exists: bool = False


class LogFollower:
    """Reads a growing field log incrementally; :meth:`read_new` is the synchronous step,
    :meth:`follow` the async stream built on it."""

    def __init__(self, path: str | Path, poll_s: float = POLL_S) -> None:
        self.path = Path(path)
        self.poll_s = poll_s
        self.state = FollowState()
        self._offset = 0
        self._pending = b""

    def read_new(self) -> list[Line]:
        """The complete lines appended since the last call (none while the file is missing).

        A file that shrank (replaced by another flight's log of the same name) is read again
        from its start."""
        try:
            size = os.stat(self.path).st_size
        except FileNotFoundError:
            return []
        self.state.exists = True
        if size < self._offset:
            self._offset, self._pending, self.state = 0, b"", FollowState(exists=True)
        out: list[Line] = []
        with self.path.open("rb") as f:
            f.seek(self._offset)
            while chunk := f.read(CHUNK_BYTES):
                self._offset += len(chunk)
                *complete, self._pending = (self._pending + chunk).split(b"\n")
                out.extend(self._parse(complete))
        self.state.partial = bool(self._pending.strip())
        return out

    def _parse(self, complete: list[bytes]) -> list[Line]:
        out = []
        for raw in complete:
            self.state.lines += 1
            text = raw.decode("utf-8", errors="replace")
            if not text.strip():
                continue
            try:
                data = json.loads(text)
                kind, _ = parse_fields(data)
            except ValueError:
                self.state.damaged.append(self.state.lines)
                continue
            if kind == "header" and self.state.lines != 1:
                self.state.damaged.append(self.state.lines)
                continue
            out.append(Line(self.state.lines, kind, data))
        return out

    async def follow(self) -> AsyncIterator[list[Line]]:
        """Batches of new lines as they are written, forever (the caller stops it): the whole
        log so far first, then what is appended, ``poll_s`` seconds apart at most."""
        while True:
            lines = self.read_new()
            if lines:
                yield lines
            await asyncio.sleep(self.poll_s)

