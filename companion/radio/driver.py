"""The radio driver interface and its registry.

A driver turns "take a reading now, here" into an RSSI in dBm. The simulated driver is built in;
third-party drivers register a factory under the entry-point group ``companion.radio_drivers``
(``name = "package.module:factory"``), called as ``factory(options: dict, context:
RadioContext) -> RadioDriver``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from importlib.metadata import entry_points
from typing import Any, Protocol

from companion.channel import PathLossModel
from companion.errors import ConfigError

ENTRY_POINT_GROUP = "companion.radio_drivers"


@dataclass(frozen=True, kw_only=True)
class RadioReading:
    """One measurement: mean RSSI over ``samples`` reads (dBm); ``saturated`` when the receiver
    clipped. ``rssi_dbm`` is NaN when nothing was received above the noise floor."""

    rssi_dbm: float
    samples: int
    saturated: bool = False

    @property
    def usable(self) -> bool:
        """A finite, unsaturated reading."""
        return math.isfinite(self.rssi_dbm) and not self.saturated


@dataclass(frozen=True, kw_only=True)
class RadioContext:
    """What a driver may need from the mission: the channel model and, for simulation, the
    target position in ENU metres and the seed."""

    channel: PathLossModel
    target_enu_m: tuple[float, float, float]
    seed: int


class RadioDriver(Protocol):
    """The plug-in interface: one reading at the vehicle's position (ENU metres).

    ``position_enu_m`` is what the companion knows of the antenna position; a real receiver
    ignores it, a simulated one uses it. A driver whose ``knows_truth`` is True reads from the
    configured ``radio.simulated_target_enu_m``, so true errors can be logged.
    """

    knows_truth: bool

    async def read(self, position_enu_m: tuple[float, float, float], samples: int,
                   dwell_s: float) -> RadioReading: ...

    async def close(self) -> None: ...


DriverFactory = Callable[[dict[str, Any], RadioContext], RadioDriver]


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
