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


def run(args: argparse.Namespace) -> int:
    from companion.live_views import live_views
    from companion.view.server import parse_serve

    serve_at = parse_serve(args.serve)
    log_path = Path(args.log)
    if not log_path.is_file():
        raise FieldLogError(f"{log_path}: no such field log (companion fly writes them under "
                            "out/flights/)")

    async def main() -> int:
        async with live_views(log_path, serve_at=serve_at, cot=None, uid=""):
            print("following the log; Ctrl-C stops")
            await asyncio.Event().wait()
        return 0

    return asyncio.run(main())
