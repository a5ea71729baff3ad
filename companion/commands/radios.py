"""``companion radios``: every radio driver and whether it is usable here, with the reason."""

from __future__ import annotations

import argparse
from collections.abc import Callable
from dataclasses import dataclass
from importlib.metadata import entry_points

NAME = "radios"
HELP = "list the radio drivers and whether each is usable on this machine"


@dataclass(frozen=True, kw_only=True)
class DriverStatus:
    """A driver name, whether its libraries load here, and why (or why not)."""

    name: str
    usable: bool
    reason: str


def _builtin_status() -> dict[str, Callable[[], tuple[bool, str]]]:
    from companion.radio import rtlsdr, sigmf_replay, soapy

    return {"simulated": lambda: (True, "built in (channel model of eq. 1)"),
            "rtlsdr": rtlsdr.status, "sigmf": sigmf_replay.status, "soapy": soapy.status}


def driver_status() -> list[DriverStatus]:
    """The status of every registered driver; a plug-in is usable when its factory loads."""
    from companion.radio.registry import ENTRY_POINT_GROUP, driver_names

    checks = _builtin_status()
    plugins = {ep.name: ep for ep in entry_points(group=ENTRY_POINT_GROUP)}
    out = []
    for name in [*checks, *(n for n in driver_names() if n not in checks)]:
        if name in checks:
            usable, reason = checks[name]()
        else:
            try:
                plugins[name].load()
                usable, reason = True, f"plug-in {plugins[name].value}"
            except (ImportError, AttributeError) as e:  # the entry point does not load
                usable, reason = False, f"plug-in {plugins[name].value} does not load: {e}"
        out.append(DriverStatus(name=name, usable=usable, reason=reason))
    return out


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """No arguments."""


def run(args: argparse.Namespace) -> int:
    rows = driver_status()
    width = max(len(r.name) for r in rows)
    for r in rows:
        print(f"{r.name:<{width}}  {'usable' if r.usable else 'UNUSABLE':<8}  {r.reason}")
    return 0
