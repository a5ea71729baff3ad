"""``companion radios``: every radio driver and whether it is usable here, with the reason."""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from companion.radio.registry import Driver

NAME = "radios"
HELP = "list the radio drivers and whether each is usable on this machine"


@dataclass(frozen=True, kw_only=True)
class DriverStatus:
    """A driver name, whether its libraries load here, and why (or why not)."""

    name: str
    usable: bool
    reason: str


def _status(driver: Driver) -> tuple[bool, str]:
    """Usable and why: the driver module's ``status()`` when it has one; a plug-in without one
    is usable when its factory loads."""
    from companion.radio.registry import LOAD_ERRORS

    plugin = "" if driver.builtin else f"plug-in {driver.value}"
    try:
        driver.entry_point.load()
    except LOAD_ERRORS as e:  # the entry point does not load
        return False, f"{plugin or driver.value} does not load: {e}"
    check = getattr(sys.modules[driver.entry_point.module], "status", None)
    if check is None:
        return True, plugin or driver.value
    usable, reason = check()
    return usable, f"{plugin}: {reason}" if plugin else reason


def driver_status() -> list[DriverStatus]:
    """The status of every registered driver, built-ins first; then every entry point a
    driver of the same name shadows (unusable: never loaded)."""
    from companion.radio.registry import registry

    found = registry()
    out = []
    for name, driver in found.drivers.items():
        usable, reason = _status(driver)
        out.append(DriverStatus(name=name, usable=usable, reason=reason))
    for other in found.shadowed:
        winner = found.drivers[other.name]
        out.append(DriverStatus(
            name=other.name, usable=False,
            reason=f"plug-in {other.value} ({other.distribution}) is shadowed by "
                   f"{winner.value} ({winner.distribution}) and never loaded; rename it"))
    return out


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """No arguments."""


def run(args: argparse.Namespace) -> int:
    from companion.errors import CompanionError
    from companion.radio.registry import registry

    rows = driver_status()
    width = max((len(r.name) for r in rows), default=0)
    for r in rows:
        print(f"{r.name:<{width}}  {'usable' if r.usable else 'UNUSABLE':<8}  {r.reason}")
    missing = registry().unregistered()
    if missing is not None:
        raise CompanionError(missing)
    return 0
