"""The ``companion`` command line: parse arguments, call one command, and turn every
:class:`~companion.errors.CompanionError` into one line on stderr and an exit code.

Commands are the modules of :mod:`companion.commands` (one module per command)."""

from __future__ import annotations

import argparse
import importlib
import importlib.metadata
import logging
import pkgutil
import sys
from collections.abc import Sequence
from types import ModuleType

import companion.commands
from companion.errors import CompanionError


def command_modules() -> list[ModuleType]:
    """The modules of companion.commands that are commands (not ``_private``), by name."""
    return [importlib.import_module(f"companion.commands.{info.name}")
            for info in sorted(pkgutil.iter_modules(companion.commands.__path__),
                               key=lambda m: m.name)
            if not info.name.startswith("_")]


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of every subcommand found in companion.commands."""
    parser = argparse.ArgumentParser(
        prog="companion",
        description="UAV flight companion for RF signal-source search and localization.")
    parser.add_argument("-v", "--verbose", action="store_true", help="log debug messages")
    parser.add_argument("--version", action="version",
                        version=f"%(prog)s {importlib.metadata.version('sssl-companion')}")
    sub = parser.add_subparsers(dest="command", required=True)
    for module in command_modules():
        command = sub.add_parser(module.NAME, help=module.HELP, description=module.HELP,
                                 epilog=getattr(module, "EPILOG", None),
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
        module.add_arguments(command)
        command.set_defaults(func=module.run)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``companion`` console script; returns the exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.DEBUG if args.verbose else logging.WARNING,
                        format="%(levelname)s %(name)s: %(message)s")
    try:
        code: int = args.func(args)
    except CompanionError as e:
        print(f"{type(e).__name__}: {e}", file=sys.stderr)
        return e.exit_code
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    return code


if __name__ == "__main__":
    sys.exit(main())
