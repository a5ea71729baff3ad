"""The radio driver registry: every driver, built in or plug-in, is an entry point.

A driver is a factory ``factory(options: dict, context: RadioContext) -> RadioDriver``
(:mod:`companion.radio.driver`) registered under the entry-point group
``companion.radio_drivers`` as ``name = "package.module:factory"``. This package declares its
own drivers the same way, in its pyproject.toml, so built-ins and plug-ins are found by one
mechanism, the interface imports no driver, and a driver's module is imported only when that
driver is built or its status asked for.

Order and clashes: this package's drivers are listed first, then plug-ins, each by name (the
metadata keeps no order of its own). A name belongs to its first claim: a built-in over any
plug-in, between plug-ins the one whose distribution Python finds first on ``sys.path``. A
later claim is shadowed: never loaded, listed in :attr:`Registry.shadowed`, logged as a warning
when its name is built and shown by ``companion radios``.

Entry points are read from the installed metadata: a checkout must be installed
(``pip install -e .``), and installed again when the drivers in pyproject.toml change.
"""

from __future__ import annotations

import logging
import re
from dataclasses import dataclass
from importlib.metadata import EntryPoint, entry_points
from typing import Any

from companion.errors import ConfigError
from companion.radio.driver import DriverFactory, RadioContext, RadioDriver

log = logging.getLogger(__name__)

ENTRY_POINT_GROUP = "companion.radio_drivers"
DISTRIBUTION = "sssl-companion"
"""The distribution (normalized name) whose entry points are the built-in drivers."""
LOAD_ERRORS = (ImportError, AttributeError)
"""What loading an entry point raises when its module or its factory is not there."""


def _normalized(name: str) -> str:
    """A distribution name as PEP 503 compares them."""
    return re.sub(r"[-_.]+", "-", name).lower()


@dataclass(frozen=True, kw_only=True)
class Driver:
    """One registered driver: its name, its entry point (``module:factory``) and the
    distribution that declares it."""

    name: str
    entry_point: EntryPoint
    distribution: str

    @property
    def builtin(self) -> bool:
        """Declared by this package."""
        return _normalized(self.distribution) == DISTRIBUTION

    @property
    def value(self) -> str:
        """``module:factory``."""
        return self.entry_point.value

    def load(self) -> DriverFactory:
        """Import the factory; ConfigError naming ``radio.driver`` when it does not load."""
        try:
            factory: DriverFactory = self.entry_point.load()
        except LOAD_ERRORS as e:
            raise ConfigError("radio.driver", f"the {self.name} driver ({self.value}, from "
                                              f"{self.distribution}) does not load: "
                                              f"{type(e).__name__}: {e}") from e
        return factory


@dataclass(frozen=True)
class Registry:
    """The driver of every name (built-ins first, each group by name) and the entry points
    they shadow."""

    drivers: dict[str, Driver]
    shadowed: list[Driver]

    def unregistered(self) -> str | None:
        """Why none of this package's own drivers is here (None: they are)."""
        if any(d.builtin for d in self.drivers.values()):
            return None
        return (f"none of {DISTRIBUTION}'s own drivers is registered: its installed metadata "
                "predates them or it is not installed; run `pip install -e .` in the checkout")


def registry() -> Registry:
    """Every driver entry point installed now (read afresh: a plug-in installed since counts)."""
    found = [Driver(name=ep.name, entry_point=ep,
                    distribution=ep.dist.name if ep.dist is not None else "an unknown source")
             for ep in entry_points(group=ENTRY_POINT_GROUP)]
    claims: dict[str, Driver] = {}
    shadowed = []
    for driver in sorted(found, key=lambda d: not d.builtin):  # stable: sys.path order within
        if driver.name in claims:
            shadowed.append(driver)
        else:
            claims[driver.name] = driver
    listed = sorted(claims.values(), key=lambda d: (not d.builtin, d.name))
    return Registry({d.name: d for d in listed}, shadowed)


def driver_names() -> list[str]:
    """Every driver name available here: built in first, then plug-ins."""
    return list(registry().drivers)


def make_driver(name: str, options: dict[str, Any], context: RadioContext) -> RadioDriver:
    """Build the driver ``name``; ConfigError naming ``radio.driver`` when it is unknown or
    does not load."""
    found = registry()
    driver = found.drivers.get(name)
    if driver is None:
        missing = found.unregistered()
        raise ConfigError("radio.driver", f"unknown driver {name!r}; available: "
                                          f"{', '.join(found.drivers) or 'none'}"
                                          f"{'' if missing is None else f' ({missing})'}")
    for other in found.shadowed:
        if other.name == name:
            log.warning("radio driver %r: %s (%s) shadows %s (%s), which is never loaded",
                        name, driver.value, driver.distribution, other.value,
                        other.distribution)
    return driver.load()(options, context)
