"""Sensor models: GPS (warm-up, correlated noise, a glitch window) and the battery (drain,
voltage, the low-battery threshold)."""

from __future__ import annotations

import math
import random
from dataclasses import dataclass


@dataclass(frozen=True, kw_only=True)
class GpsConfig:
    """GPS behaviour; times in simulated seconds since boot, distances in metres.

    ``warmup_s`` is the time to the first 3D fix (None: the autopilot profile's).
    ``noise_m`` is the standard deviation of a first-order Gauss-Markov horizontal error with
    correlation time ``noise_tau_s`` (0 disables noise). During the glitch window the reported
    position jumps by ``glitch_north_m``/``glitch_east_m`` and the reported accuracy degrades.
    """

    warmup_s: float | None = None
    noise_m: float = 0.0
    noise_tau_s: float = 5.0
    glitch_start_s: float | None = None
    glitch_duration_s: float = 0.0
    glitch_north_m: float = 50.0
    glitch_east_m: float = 0.0
    satellites: int = 14


@dataclass(frozen=True, kw_only=True)
class GpsFix:
    """What the GPS reports at one instant: fix type (MAVLink GPS_FIX_TYPE), the error added to
    the true position (m north/east), and horizontal/vertical accuracy (m)."""

    fix_type: int
    error_north_m: float
    error_east_m: float
    eph_m: float
    epv_m: float
    satellites: int

    @property
    def has_3d_fix(self) -> bool:
        """True for a 3D fix or better."""
        return self.fix_type >= 3


class GpsModel:
    """Reports a fix ``warmup_s`` simulated seconds after boot, with noise and an optional
    glitch."""

    def __init__(self, config: GpsConfig, *, warmup_s: float, seed: int = 0) -> None:
        self.config = config
        self.warmup_s = warmup_s
        self._rng = random.Random(seed)
        self._err_north_m = 0.0
        self._err_east_m = 0.0

    def in_glitch(self, t_sim_s: float) -> bool:
        """True inside the glitch window."""
        start = self.config.glitch_start_s
        return start is not None and start <= t_sim_s < start + self.config.glitch_duration_s

    def step(self, dt_s: float) -> None:
        """Advance the correlated noise by ``dt_s`` simulated seconds."""
        sigma, tau = self.config.noise_m, self.config.noise_tau_s
        if sigma <= 0.0:
            return
        # Gauss-Markov: e' = a e + sigma sqrt(1 - a^2) w, a = exp(-dt / tau).
        a = math.exp(-dt_s / tau)
        b = sigma * math.sqrt(1.0 - a * a)
        self._err_north_m = a * self._err_north_m + b * self._rng.gauss(0.0, 1.0)
        self._err_east_m = a * self._err_east_m + b * self._rng.gauss(0.0, 1.0)

    def fix(self, t_sim_s: float) -> GpsFix:
        """The fix reported at simulated time ``t_sim_s``."""
        cfg = self.config
        if t_sim_s < self.warmup_s:
            return GpsFix(
                fix_type=1,
                error_north_m=0.0,
                error_east_m=0.0,
                eph_m=99.99,
                epv_m=99.99,
                satellites=0,
            )
        north, east = self._err_north_m, self._err_east_m
        eph = 0.8 + cfg.noise_m
        if self.in_glitch(t_sim_s):
            north += cfg.glitch_north_m
            east += cfg.glitch_east_m
            eph = 5.0 + math.hypot(cfg.glitch_north_m, cfg.glitch_east_m) / 2.0
        return GpsFix(
            fix_type=3,
            error_north_m=north,
            error_east_m=east,
            eph_m=eph,
            epv_m=1.5 * eph,
            satellites=cfg.satellites,
        )


@dataclass(frozen=True, kw_only=True)
class BatteryConfig:
    """A 4S pack: ``drain_pct_per_min`` of capacity per simulated minute while armed (a tenth of
    it while disarmed); below ``low_pct`` the vehicle returns to launch."""

    start_pct: float = 100.0
    drain_pct_per_min: float = 1.0
    low_pct: float = 20.0
    cells: int = 4
    full_cell_v: float = 4.2
    empty_cell_v: float = 3.5
    capacity_mah: float = 5000.0


class BatteryModel:
    """Remaining charge in percent and the voltage it implies."""

    def __init__(self, config: BatteryConfig) -> None:
        self.config = config
        self.remaining_pct = config.start_pct
        self.current_a = 0.0

    def step(self, dt_s: float, armed: bool) -> None:
        """Drain for ``dt_s`` simulated seconds."""
        rate_pct_s = self.config.drain_pct_per_min / 60.0 * (1.0 if armed else 0.1)
        self.remaining_pct = max(0.0, self.remaining_pct - rate_pct_s * dt_s)
        # I = C * rate: capacity (Ah) times the fraction drained per hour.
        self.current_a = self.config.capacity_mah / 1000.0 * rate_pct_s * 36.0

    @property
    def voltage_v(self) -> float:
        """Pack voltage in volts, linear in remaining charge."""
        cfg = self.config
        cell_v = cfg.empty_cell_v + (cfg.full_cell_v - cfg.empty_cell_v) * self.remaining_pct / 100
        return cell_v * cfg.cells

    @property
    def consumed_mah(self) -> float:
        """Charge drawn since boot in mAh."""
        return (self.config.start_pct - self.remaining_pct) / 100.0 * self.config.capacity_mah

    @property
    def low(self) -> bool:
        """True at or below the low-battery threshold."""
        return self.remaining_pct <= self.config.low_pct
