"""The radio driver registry: the built-in drivers and the plug-ins, by name.

Third-party drivers register a factory under the entry-point group ``companion.radio_drivers``
(``name = "package.module:factory"``). The registry stands above the drivers it names, so the
interface (:mod:`companion.radio.driver`) imports none of them.
"""

from __future__ import annotations

from importlib.metadata import entry_points
from typing import Any

from companion.errors import ConfigError
from companion.radio.driver import DriverFactory, RadioContext, RadioDriver

ENTRY_POINT_GROUP = "companion.radio_drivers"


def _builtin() -> dict[str, DriverFactory]:
    from companion.radio import rtlsdr, soapy
    from companion.radio.sigmf_replay import SigMFReplay
    from companion.radio.simulated import SimulatedRadio

    return {"simulated": SimulatedRadio.from_options, "rtlsdr": rtlsdr.from_options,
            "sigmf": SigMFReplay.from_options, "soapy": soapy.from_options}


def _plugins() -> dict[str, DriverFactory]:
    return {ep.name: ep.load() for ep in entry_points(group=ENTRY_POINT_GROUP)}


def driver_names() -> list[str]:
    """Every driver name available here: built in first, then plug-ins."""
    return [*_builtin(), *(n for n in _plugins() if n not in _builtin())]


def make_driver(name: str, options: dict[str, Any], context: RadioContext) -> RadioDriver:
    """Build the driver ``name``; ConfigError naming ``radio.driver`` when unknown."""
    factories = {**_plugins(), **_builtin()}
    if name not in factories:
        raise ConfigError("radio.driver", f"unknown driver {name!r}; available: "
                                          f"{', '.join(driver_names())}")
    return factories[name](options, context)
