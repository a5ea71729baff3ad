"""A held-out family of receiver logs, from a generator that shares nothing with
``companion.world`` or ``companion.analysis.synthetic`` (and no default was tuned on it).

Each seed draws one world and writes the CSV a receiver on a lawnmower survey would log
(``time, lat, lon, alt, rssi_db``): what ``companion analyze FLIGHT.csv`` reads with no mission.

- Survey: a W x H rectangle (300-500 m a side), its south-west corner at the take-off point,
  legs east-west or north-south 35-60 m apart, flown at 5-9 m/s (slowing into each turn) at
  30-60 m above take-off, logged at 10-30 Hz; the log starts and ends with a few seconds on the
  ground (climb and descent at 2 m/s).
- Positions as a GPS logs them: horizontal Gauss-Markov error (0.3-1.5 m, 10 s), altitude
  jitter (0.1-0.5 m per sample).
- Channel: RSSI = A - 10 n log10(d) + X(p) + e, n 2-6, A -45..-15 dBm at 1 m, d the 3-D
  distance; X a *spatial* Gaussian field (so a revisited place reads the same shadowing) with
  exponential covariance sigma^2 exp(-r / dc), sigma 4-10 dB, dc 10-80 m, drawn by random
  Fourier features (the spectral density of the 2-D exponential covariance is a bivariate
  Cauchy of scale 1/dc); e fast fading, 1.5-3 dB i.i.d.; readings rounded to 0.5 dB; 5-20 %
  of readings lost (half in bursts of 1-3 s).
- Emitter: ``inside`` a world drawn uniformly in the survey shrunk by 10 % a side; else 50-200 m
  beyond a random edge, uniformly along it.

Frames: ENU metres about the take-off point, WGS84 through pymap3d (not the project's geo).
"""

from __future__ import annotations

import csv
import itertools
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt
import pymap3d

FloatArray = npt.NDArray[np.float64]

ORIGIN = (46.5191, 6.5668, 380.0)
"""Take-off point of every world (WGS84 degrees, metres AMSL): a field by Lake Geneva."""
FEATURES = 600
"""Random Fourier features of the shadowing field."""
CLIMB_M_S = 2.0
GROUND_S = 4.0


@dataclass(frozen=True)
class World:
    """One held-out world (see the module docstring); lengths metres, angles degrees."""

    seed: int
    inside: bool
    width_m: float
    height_m: float
    spacing_m: float
    legs_east: bool
    altitude_m: float
    speed_m_s: float
    rate_hz: float
    gps_sigma_m: float
    alt_jitter_m: float
    exponent: float
    a_dbm: float
    sigma_db: float
    decorrelation_m: float
    fading_db: float
    dropout: float
    emitter_enu_m: tuple[float, float]

    @property
    def emitter_wgs84(self) -> tuple[float, float]:
        """The emitter's latitude and longitude (degrees)."""
        lat, lon, _ = pymap3d.enu2geodetic(*self.emitter_enu_m, 0.0, *ORIGIN)
        return float(lat), float(lon)

    def beyond_edge_m(self) -> float:
        """How far the emitter lies outside the survey rectangle (0 inside), metres."""
        e, n = self.emitter_enu_m
        dx = max(-e, e - self.width_m, 0.0)
        dy = max(-n, n - self.height_m, 0.0)
        return math.hypot(dx, dy)

    def compass(self) -> str:
        """The compass point of the emitter from the survey's centre."""
        e = self.emitter_enu_m[0] - self.width_m / 2
        n = self.emitter_enu_m[1] - self.height_m / 2
        points = ("N", "NE", "E", "SE", "S", "SW", "W", "NW")
        return points[round((math.degrees(math.atan2(e, n)) % 360.0) / 45.0) % 8]


def draw_world(seed: int, inside: bool) -> World:
    """The world of ``seed`` (its emitter inside the survey or outside it)."""
    rng = np.random.default_rng([seed, 20261225])
    width, height = rng.uniform(300.0, 500.0, 2)
    if inside:
        emitter = (rng.uniform(0.1, 0.9) * width, rng.uniform(0.1, 0.9) * height)
    else:
        side, beyond, along = int(rng.integers(4)), rng.uniform(50.0, 200.0), rng.uniform()
        emitter = [(along * width, -beyond), (along * width, height + beyond),
                   (-beyond, along * height), (width + beyond, along * height)][side]
    return World(seed=seed, inside=inside, width_m=float(width), height_m=float(height),
                 spacing_m=float(rng.uniform(35.0, 60.0)), legs_east=bool(rng.integers(2)),
                 altitude_m=float(rng.uniform(30.0, 60.0)),
                 speed_m_s=float(rng.uniform(5.0, 9.0)), rate_hz=float(rng.uniform(10.0, 30.0)),
                 gps_sigma_m=float(rng.uniform(0.3, 1.5)),
                 alt_jitter_m=float(rng.uniform(0.1, 0.5)),
                 exponent=float(rng.uniform(2.0, 6.0)), a_dbm=float(rng.uniform(-45.0, -15.0)),
                 sigma_db=float(rng.uniform(4.0, 10.0)),
                 decorrelation_m=float(rng.uniform(10.0, 80.0)),
                 fading_db=float(rng.uniform(1.5, 3.0)), dropout=float(rng.uniform(0.05, 0.2)),
                 emitter_enu_m=(float(emitter[0]), float(emitter[1])))


def flight_path(world: World) -> FloatArray:
    """The true positions (N, 3) ENU metres at the log's rate: ground, climb, the legs (speed
    easing to a third into each turn), descent, ground."""
    if world.legs_east:
        long_side, short_side = world.width_m, world.height_m
    else:
        long_side, short_side = world.height_m, world.width_m
    legs = int(short_side // world.spacing_m) + 1
    corners = []
    for k in range(legs):
        a, b = (0.0, long_side) if k % 2 == 0 else (long_side, 0.0)
        corners += [(a, k * world.spacing_m), (b, k * world.spacing_m)]
    xy = np.array(corners)
    if not world.legs_east:
        xy = xy[:, ::-1]
    dt = 1.0 / world.rate_hz
    points: list[FloatArray] = [np.zeros((int(GROUND_S / dt), 3))]
    climb = np.arange(0.0, world.altitude_m, CLIMB_M_S * dt)
    points.append(np.column_stack([np.zeros_like(climb), np.zeros_like(climb), climb]))
    for p, q in itertools.pairwise(xy):
        length = float(np.hypot(*(q - p)))
        s, travelled = [], 0.0
        while travelled < length:
            s.append(travelled)
            edge = min(travelled, length - travelled)
            ease = min(1.0, 1.0 / 3.0 + edge / 20.0)  # a third of the speed at the corner
            travelled += world.speed_m_s * ease * dt
        f = np.asarray(s)[:, None] / length
        leg = p + f * (q - p)
        points.append(np.column_stack([leg, np.full(len(leg), world.altitude_m)]))
    end = xy[-1]
    down = np.arange(world.altitude_m, 0.0, -CLIMB_M_S * dt)
    points.append(np.column_stack([np.full_like(down, end[0]), np.full_like(down, end[1]), down]))
    points.append(np.column_stack([np.full(int(GROUND_S / dt), end[0]),
                                   np.full(int(GROUND_S / dt), end[1]),
                                   np.zeros(int(GROUND_S / dt))]))
    return np.vstack(points)


def shadowing_db(world: World, xy_m: FloatArray, rng: np.random.Generator) -> FloatArray:
    """The spatial field X at ``xy_m`` (N, 2): random Fourier features of the exponential
    covariance sigma^2 exp(-r / dc)."""
    g = rng.standard_normal((FEATURES, 2))
    u = np.abs(rng.standard_normal(FEATURES))
    w = g / (world.decorrelation_m * np.maximum(u, 1e-9)[:, None])
    phase = rng.uniform(0.0, 2.0 * math.pi, FEATURES)
    return world.sigma_db * math.sqrt(2.0 / FEATURES) * np.cos(xy_m @ w.T + phase).sum(axis=1)


def _gps_error(n: int, rate_hz: float, sigma_m: float, rng: np.random.Generator) -> FloatArray:
    """Gauss-Markov horizontal error (n, 2) with a 10 s correlation time."""
    rho = math.exp(-1.0 / (10.0 * rate_hz))
    out = np.empty((n, 2))
    out[0] = rng.standard_normal(2) * sigma_m
    kicks = rng.standard_normal((n, 2)) * sigma_m * math.sqrt(1.0 - rho * rho)
    for k in range(1, n):
        out[k] = rho * out[k - 1] + kicks[k]
    return out


def write_world_csv(world: World, path: Path) -> int:
    """Write the world's receiver log; returns the rows written."""
    rng = np.random.default_rng([world.seed, 7])
    true = flight_path(world)
    n = len(true)
    d = np.linalg.norm(true - np.array([*world.emitter_enu_m, 0.0]), axis=1)
    rssi = (world.a_dbm - 10.0 * world.exponent * np.log10(np.maximum(d, 1.0))
            + shadowing_db(world, true[:, :2], rng) + rng.normal(0.0, world.fading_db, n))
    rssi = np.round(rssi * 2.0) / 2.0
    lost = rng.random(n) < world.dropout / 2.0
    for _ in range(int(world.dropout / 2.0 * n / (2.0 * world.rate_hz)) + 1):
        start = int(rng.integers(n))
        lost[start:start + int(rng.uniform(1.0, 3.0) * world.rate_hz)] = True
    logged = true.copy()
    logged[:, :2] += _gps_error(n, world.rate_hz, world.gps_sigma_m, rng)
    logged[:, 2] += rng.normal(0.0, world.alt_jitter_m, n)
    lat, lon, alt = pymap3d.enu2geodetic(logged[:, 0], logged[:, 1], logged[:, 2], *ORIGIN)
    with path.open("w", newline="", encoding="utf-8") as f:
        out = csv.writer(f)
        out.writerow(["time", "lat", "lon", "alt", "rssi_db"])
        for k in range(n):
            out.writerow([f"{k / world.rate_hz:.3f}", f"{lat[k]:.8f}", f"{lon[k]:.8f}",
                          f"{alt[k]:.2f}", "" if lost[k] else f"{rssi[k]:.1f}"])
    return n
