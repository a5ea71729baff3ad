"""Altitude errors: where the vehicle's altitude datum puts home, and how well it holds a height.

Two errors, both seeded (one draw per boot, then a random process on simulated time):

- the **home offset**: the AMSL altitude the autopilot reports for the ground at home differs
  from the configured home altitude by a constant per boot. It moves every reported AMSL
  altitude (HOME_POSITION, GLOBAL_POSITION_INT.alt, GPS_RAW_INT, VFR_HUD, ALTITUDE), not the
  body: the GPS reports, the body flies.
- the **hold error**: the body flies above or below the commanded height by a per-boot bias
  plus first-order Gauss-Markov jitter. It moves the body, and so the relative altitude it
  reports too.
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass, replace

from .kinematics import Setpoint

MIN_HELD_UP_M = 1.0
"""Below this commanded height (m above home) the height is held exactly: near the ground a
hold error would be a touchdown."""


@dataclass(frozen=True, kw_only=True)
class AltitudeErrors:
    """One autopilot's altitude errors, in metres and simulated seconds.

    ``home_offset_m`` is the range (low, high) the per-boot home offset is drawn from (uniform);
    the hold error is a bias drawn uniformly from +-``hold_bias_m`` plus Gauss-Markov jitter of
    standard deviation ``hold_sigma_m`` and correlation time ``hold_tau_s``.
    """

    home_offset_m: tuple[float, float]
    hold_bias_m: float
    hold_sigma_m: float
    hold_tau_s: float


class AltitudeModel:
    """The altitude errors of one boot of one vehicle."""

    def __init__(self, errors: AltitudeErrors, seed: int = 0) -> None:
        self.errors = errors
        self._rng = random.Random(f"altitude:{seed}")
        self.home_offset_m = self._rng.uniform(*errors.home_offset_m)
        self._bias_m = self._rng.uniform(-errors.hold_bias_m, errors.hold_bias_m)
        self._jitter_m = self._rng.gauss(0.0, errors.hold_sigma_m)  # started stationary

    @property
    def hold_error_m(self) -> float:
        """Height of the body above the commanded height now, m."""
        return self._bias_m + self._jitter_m

    def step(self, dt_s: float) -> None:
        """Advance the jitter ``dt_s`` simulated seconds."""
        # Gauss-Markov: e' = a e + sigma sqrt(1 - a^2) w, a = exp(-dt / tau).
        a = math.exp(-dt_s / self.errors.hold_tau_s)
        b = self.errors.hold_sigma_m * math.sqrt(1.0 - a * a)
        self._jitter_m = a * self._jitter_m + b * self._rng.gauss(0.0, 1.0)

    def held(self, setpoint: Setpoint | None) -> Setpoint | None:
        """``setpoint`` as the body flies it: its height moved by the hold error (not on a
        descent to the ground, nor below MIN_HELD_UP_M)."""
        if setpoint is None or setpoint.descend_only or setpoint.up_m < MIN_HELD_UP_M:
            return setpoint
        return replace(setpoint, up_m=setpoint.up_m + self.hold_error_m)
