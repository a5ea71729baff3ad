"""The simulated radio: the channel model of eq. (1) around a known target.

Shadowing is a property of the place, so it is drawn once per reading from a generator seeded
like ``companion simulate``'s fixed-target experiment (seed, stream 1, target 0): the k-th
reading of a flight gets the shadowing of trial 0's k-th waypoint. ``sample_noise_db`` adds
independent receiver noise per sample, averaged over the samples of a reading.
"""

from __future__ import annotations

import asyncio
import math
from typing import Any

import numpy as np

from companion.errors import ConfigError
from companion.radio.driver import RadioContext, RadioReading

FIXED_TARGET_STREAM = 1


class SimulatedRadio:
    """A RadioDriver computing RSSI from the true distance to the configured target."""

    knows_truth = True

    def __init__(self, context: RadioContext, sample_noise_db: float = 0.0) -> None:
        self._context = context
        self._target = np.asarray(context.target_enu_m, dtype=float)
        self._rng = np.random.default_rng([context.seed, FIXED_TARGET_STREAM, 0])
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
        """One reading: eq. (1) at the true distance with this place's shadowing."""
        if dwell_s > 0:
            await asyncio.sleep(dwell_s)
        distance = self.true_range_m(position_enu_m)
        rssi = float(self._context.channel.sample_rssi_dbm(np.array(distance), self._rng))
        if self._sample_noise_db > 0 and math.isfinite(rssi):
            rssi += float(np.mean(self._sample_rng.normal(0.0, self._sample_noise_db, samples)))
        return RadioReading(rssi_dbm=rssi, samples=samples)

    async def close(self) -> None:
        """Nothing to release."""


def status() -> tuple[bool, str]:
    """Always usable: it needs no receiver and no library."""
    return True, "built in (channel model of eq. 1)"
