"""``companion view``: serve the live page of a field log, finished or still being written."""

from __future__ import annotations

import argparse
import asyncio
from pathlib import Path

from companion.errors import FieldLogError

NAME = "view"
HELP = "serve the live web page of a field log (follows it while another process writes it)"


def add_arguments(view: argparse.ArgumentParser) -> None:
    view.add_argument("log", help="field log, e.g. out/flights/paper-20260101-120000.jsonl")
    view.add_argument("--serve", default="127.0.0.1:8765", metavar="[HOST:]PORT",
                      help="where to serve the page (default 127.0.0.1:8765, loopback only)")
    view.add_argument("--tiles", metavar="URL",
                      help="draw map tiles under the map from this tile URL template, e.g. "
                           "http://127.0.0.1:8080/{z}/{x}/{y}.png; never required")
    view.add_argument("--cot", metavar="URL",
                      help="also send the log's vehicle and estimate as Cursor-on-Target to "
                           "TAK, as fly --cot does: udp://239.2.3.1:6969 (multicast), "
                           "udp://HOST:PORT or tcp://HOST:PORT")


def _mission_name(log_path: Path) -> str:
    """The header's mission name (the CoT uids' prefix, as fly uses it); the file's stem
    when the first line is not a header yet."""
    from companion.fieldlog import parse_line

    with log_path.open(encoding="utf-8", errors="replace") as f:
        first = f.readline()
    try:
        kind, header = parse_line(first)
    except ValueError:
        return log_path.stem
    name = (header.get("mission") or {}).get("name") if kind == "header" else None
    return str(name) if name else log_path.stem


def run(args: argparse.Namespace) -> int:
    from companion.cot import parse_cot_url
    from companion.live_views import live_views
    from companion.view.server import parse_serve, parse_tiles

    serve_at = parse_serve(args.serve)
    tiles = parse_tiles(args.tiles) if args.tiles else None
    cot = parse_cot_url(args.cot) if args.cot else None
    log_path = Path(args.log)
    if not log_path.is_file():
        raise FieldLogError(f"{log_path}: no such field log (companion fly writes them under "
                            "out/flights/)")
    uid = _mission_name(log_path)

    async def main() -> int:
        async with live_views(log_path, serve_at=serve_at, cot=cot, uid=uid, tiles=tiles,
                              flight=False):
            print("following the log; Ctrl-C stops")
            await asyncio.Event().wait()
        return 0

    return asyncio.run(main())
