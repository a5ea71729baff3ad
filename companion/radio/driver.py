"""The radio driver interface.

A driver turns "take a reading now, here" into an RSSI in dBm. A driver is built by a factory
``factory(options: dict, context: RadioContext) -> RadioDriver``, found by name in the registry
(:mod:`companion.radio.registry`); its module may define ``status() -> tuple[bool, str]``,
whether it is usable on this machine and why, which ``companion radios`` shows. This module
imports no driver.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

from companion.channel import PathLossModel
from companion.world import SimulatedWorld


@dataclass(frozen=True, kw_only=True)
class RadioReading:
    """One measurement: mean RSSI over ``samples`` reads (dBm, or uncalibrated dB for a
    receiver without a calibration); ``saturated`` when the receiver clipped. ``rssi_dbm`` is
    NaN when nothing was received above the noise floor. ``quality`` is the driver's detection
    quality of the reading (driver-defined scale, higher is better; None = not given), which
    ``radio.min_quality`` gates."""

    rssi_dbm: float
    samples: int
    saturated: bool = False
    quality: float | None = None

    @property
    def usable(self) -> bool:
        """A finite, unsaturated reading."""
        return math.isfinite(self.rssi_dbm) and not self.saturated


@dataclass(frozen=True, kw_only=True)
class RadioContext:
    """What a driver may need from the mission: the channel model and, for simulation, the
    target position in ENU metres, the seed and the simulated world (None: ``channel`` itself,
    independent shadowing per reading)."""

    channel: PathLossModel
    target_enu_m: tuple[float, float, float]
    seed: int
    world: SimulatedWorld | None = None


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
