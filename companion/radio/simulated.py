"""The simulated radio: readings of the simulated world (:mod:`companion.world`) around a
known target.

The flight's world is trial 0 of ``companion simulate``'s fixed-target experiment (key seed,
stream 1, target 0). With correlated shadowing (``radio.shadowing_decorrelation_m`` > 0) it is
that trial's shadowing field, so a spot read twice reads alike and a waypoint reads what trial 0
reads there; with independent shadowing the k-th reading of a flight gets the shadowing (and the
dropout draw) of trial 0's k-th waypoint. ``sample_noise_db`` adds independent receiver noise
per sample, averaged over the samples of a reading. A reading costs one evaluation of the field
(:data:`companion.world.FEATURES` cosines), microseconds, so 30 Hz sampling is cheap.
"""

from __future__ import annotations

import asyncio
import math
from typing import Any

import numpy as np

from companion.errors import ConfigError
from companion.radio.driver import RadioContext, RadioReading
from companion.world import SimulatedWorld

FIXED_TARGET_STREAM = 1


class SimulatedRadio:
    """A RadioDriver reading the simulated world (``context.world``; None: ``context.channel``
    with independent shadowing) around the configured target."""

    knows_truth = True

    def __init__(self, context: RadioContext, sample_noise_db: float = 0.0) -> None:
        self._target = np.asarray(context.target_enu_m, dtype=float)
        world = context.world or SimulatedWorld(channel=context.channel)
        self._world = world.draw(self._target, field_key=(context.seed, FIXED_TARGET_STREAM, 0))
        self._sample_rng = np.random.default_rng([context.seed, FIXED_TARGET_STREAM, 0, 1])
        self._sample_noise_db = sample_noise_db

    @staticmethod
    def from_options(options: dict[str, Any], context: RadioContext) -> SimulatedRadio:
        """Factory for the registry; the only option is ``sample_noise_db`` (>= 0)."""
        unknown = set(options) - {"sample_noise_db"}
        if unknown:
            raise ConfigError(f"radio.options.{sorted(unknown)[0]}",
                              "unknown option of the simulated driver (known: sample_noise_db)")
        noise = options.get("sample_noise_db", 0.0)
        if not isinstance(noise, int | float) or noise < 0:
            raise ConfigError("radio.options.sample_noise_db", "must be a number >= 0")
        return SimulatedRadio(context, float(noise))

    def true_range_m(self, position_enu_m: tuple[float, float, float]) -> float:
        """Distance from ``position_enu_m`` to the simulated target, metres."""
        return float(np.linalg.norm(np.asarray(position_enu_m) - self._target))

    async def read(self, position_enu_m: tuple[float, float, float], samples: int,
                   dwell_s: float) -> RadioReading:
        """One reading of the world at ``position_enu_m`` (ENU metres), dBm; NaN if lost."""
        if dwell_s > 0:
            await asyncio.sleep(dwell_s)
        rssi = float(self._world.rssi_dbm(np.asarray([position_enu_m], dtype=float))[0])
        if self._sample_noise_db > 0 and math.isfinite(rssi):
            rssi += float(np.mean(self._sample_rng.normal(0.0, self._sample_noise_db, samples)))
        return RadioReading(rssi_dbm=rssi, samples=samples)

    async def close(self) -> None:
        """Nothing to release."""


def status() -> tuple[bool, str]:
    """Always usable: it needs no receiver and no library."""
    return True, "built in (the simulated world: eq. 1, shadowing, antenna, dropouts)"
