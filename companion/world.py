"""The simulated RF world: where ``companion simulate`` and the simulated radio get their readings.

The estimators convert readings with the model they assume (eq. 1, ``Radio.channel()``); the
world may differ from it, as real flights do (docs/channel.md):

* its own eq. (1) parameters (``radio.truth.exponent``, ``radio.truth.pl0_db``);
* the receiving antenna's elevation pattern (``radio.truth.antenna``; a vertical half-wave
  dipole has a null overhead);
* shadowing correlated in space (Gudmundson's exponential model, decorrelation distance
  ``radio.shadowing_decorrelation_m``), drawn as a field: a spot read twice reads alike;
* readings lost at random (``radio.truth.dropout_pct``) and below the receiver's sensitivity.

Positions are ENU metres, powers dBm, gains and shadowing dB. Every draw is seeded by a key of
integers (:class:`numpy.random.SeedSequence` entropy), so a run is reproducible.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from companion.channel import PathLossModel

FloatArray = npt.NDArray[np.float64]
Float32Array = npt.NDArray[np.float32]

Antenna = Callable[[FloatArray, FloatArray], FloatArray]
"""An antenna's gain (dB, relative to the horizon) towards a point ``horizontal_m`` away and
``vertical_m`` below or above (metres, arrays of one shape)."""

FEATURES = 128
"""Random Fourier features per field realisation (docs/channel.md: accuracy and cost)."""

DIPOLE_FLOOR_DB = -40.0
"""The dipole's gain is floored here: its null overhead is never perfect (feed line, airframe,
tilt), and the field data show drops of up to 40 dB."""

DROPOUT_STREAM = 2
"""Dropouts of a set of reads seeded ``(*reads_key, DROPOUT_STREAM)``."""

_BLOCK_VALUES = 1 << 17
"""Phases evaluated at once by a field (512 kB of float32), so the work stays in cache."""


def dipole_gain_db(horizontal_m: FloatArray, vertical_m: FloatArray) -> FloatArray:
    """Power gain of a vertical half-wave dipole relative to the horizon, dB, floored at
    :data:`DIPOLE_FLOOR_DB`; the point is ``horizontal_m`` away and ``vertical_m`` below or
    above the antenna (metres).

    The field pattern is F(theta) = cos(pi/2 cos theta) / sin theta, theta from the dipole's axis
    (Balanis, *Antenna Theory*, 3rd ed., Sec. 4.6); at elevation eps = 90 deg - theta (a
    receiver above a ground emitter sees it at the depression angle eps = atan2(vertical,
    horizontal)) the gain is G = 20 log10 |cos(pi/2 sin eps) / cos eps|: 0 dB at the horizon,
    -3 dB at 39 deg, a null overhead. Computed as sin(pi sin^2(theta/2)) / sin theta (the same
    quantity, as cos(pi/2 cos theta) = sin(pi/2 (1 - cos theta))) with
    sin^2(theta/2) = h^2 / (2 d (d + |v|)) and sin theta = h / d, which has no 0/0 near the null.
    """
    h = np.abs(np.asarray(horizontal_m, dtype=float))
    v = np.abs(np.asarray(vertical_m, dtype=float))
    d = np.hypot(h, v)
    with np.errstate(divide="ignore", invalid="ignore"):
        pattern = np.sin(np.pi * h**2 / (2.0 * d * (d + v))) * d / h
        gain = 20.0 * np.log10(np.abs(pattern))
    return np.maximum(np.where(h > 0, gain, DIPOLE_FLOOR_DB), DIPOLE_FLOOR_DB)


ANTENNAS: dict[str, Antenna | None] = {"isotropic": None, "dipole": dipole_gain_db}
"""The receiving antennas of ``radio.truth.antenna`` (None: the same gain every way)."""


@dataclass(frozen=True)
class ShadowingField:
    """Realisations (one per batch element) of a Gaussian field of shadowing, dB, with
    Gudmundson's exponential correlation exp(-|x - y| / dc) between receiver positions.

    Random Fourier features: X(x) = sum_m a_m cos(w_m . x + b_m) over :data:`FEATURES` terms,
    with w_m drawn from the covariance's spectral density (a 3-D Cauchy law of scale 1/dc),
    a_m = sigma r_m / sqrt(M) with r_m Rayleigh and b_m uniform. Each value is exactly
    N(0, sigma^2) and two values' correlation over realisations is exactly exp(-d/dc); the
    joint law of many is a Gaussian mixture (docs/channel.md).
    """

    frequency_rad_m: Float32Array
    """(*batch, M, 3) wave vectors w_m, rad/m (ENU)."""
    phase_rad: Float32Array
    """(*batch, M) phases b_m."""
    amplitude_db: Float32Array
    """(*batch, M) amplitudes a_m."""

    @staticmethod
    def draw(rng: np.random.Generator, batch: tuple[int, ...], sigma_db: float,
             decorrelation_m: float) -> ShadowingField:
        """``batch`` realisations with standard deviation ``sigma_db`` (dB) and decorrelation
        distance ``decorrelation_m`` (> 0, metres). One block of normals per realisation, so
        the first realisation is the same whatever the batch."""
        z = rng.standard_normal((*batch, FEATURES, 6))
        # a 3-D Cauchy vector: Gaussian over |N(0, 1)|; its characteristic function is
        # exp(-|t|), so E[cos(w . (x - y))] = exp(-|x - y| / dc)
        scale = decorrelation_m * np.maximum(np.abs(z[..., 3:4]), 1e-12)
        # a cos(w.x) + c sin(w.x) = r cos(w.x - atan2(c, a)), a and c ~ N(0, 1)
        return ShadowingField(
            frequency_rad_m=(z[..., :3] / scale).astype(np.float32),
            phase_rad=(-np.arctan2(z[..., 5], z[..., 4])).astype(np.float32),
            amplitude_db=(sigma_db / math.sqrt(FEATURES) * np.hypot(z[..., 4], z[..., 5])
                          ).astype(np.float32))

    @property
    def batch(self) -> tuple[int, ...]:
        """The shape of the batch of realisations."""
        return self.phase_rad.shape[:-1]

    def db(self, receivers_enu_m: npt.ArrayLike) -> FloatArray:
        """The shadowing (*batch, P), dB, at receivers (P, 3) shared by every realisation or
        (*batch, P, 3) one set per realisation (ENU metres)."""
        points = np.asarray(receivers_enu_m, dtype=np.float32)
        n_points = points.shape[-2]
        count = math.prod(self.batch)
        w = self.frequency_rad_m.reshape(count, FEATURES, 3)
        b = self.phase_rad.reshape(count, FEATURES, 1)
        a = self.amplitude_db.reshape(count, 1, FEATURES)
        shared = points.ndim == 2
        coords = np.ascontiguousarray(
            points.T if shared else points.reshape(count, n_points, 3).transpose(0, 2, 1))
        out = np.empty((count, n_points))
        block = max(1, _BLOCK_VALUES // (FEATURES * n_points))
        for s in range(0, count, block):
            e = min(s + block, count)
            c = coords if shared else coords[s:e, None]  # (3, P) or (blk, 1, 3, P)
            # phase (blk, M, P) = w . x + b
            phase = w[s:e, :, 0, None] * c[..., 0, :]
            phase += w[s:e, :, 1, None] * c[..., 1, :]
            phase += w[s:e, :, 2, None] * c[..., 2, :]
            phase += b[s:e]
            np.cos(phase, out=phase)
            out[s:e] = np.matmul(a[s:e], phase)[:, 0, :]
        return out.reshape(*self.batch, n_points)


@dataclass(frozen=True, kw_only=True)
class SimulatedWorld:
    """The true world: eq. (1) with ``channel``'s parameters (its ``noise_floor_dbm`` is the
    receiver's sensitivity, its ``shadowing_sigma_db`` the shadowing's spread), the receiving
    ``antenna`` (None: isotropic), shadowing correlated over ``decorrelation_m`` metres
    (0: independent per reading) and ``dropout_pct`` percent of readings lost at random."""

    channel: PathLossModel
    decorrelation_m: float = 0.0
    antenna: Antenna | None = None
    dropout_pct: float = 0.0

    def __post_init__(self) -> None:
        if not self.decorrelation_m >= 0:
            raise ValueError(f"decorrelation_m must be >= 0, got {self.decorrelation_m}")
        if not 0 <= self.dropout_pct <= 100:
            raise ValueError(f"dropout_pct must be in [0, 100], got {self.dropout_pct}")

    def mean_rssi_dbm(self, receivers_enu_m: npt.ArrayLike,
                      target_enu_m: npt.ArrayLike) -> FloatArray:
        """Expected RSSI (..., P) at receivers (..., P, 3) from the target (..., 3), dBm: eq. (1)
        at the true distance plus the antenna's gain towards the target."""
        offset = np.asarray(receivers_enu_m, dtype=float) - np.asarray(target_enu_m,
                                                                        dtype=float)[..., None, :]
        mean = self.channel.mean_rssi_dbm(np.linalg.norm(offset, axis=-1))
        if self.antenna is None:
            return mean
        return mean + self.antenna(np.hypot(offset[..., 0], offset[..., 1]), offset[..., 2])

    def draw(self, target_enu_m: npt.ArrayLike, *, field_key: Sequence[int],
             reads_key: Sequence[int] | None = None, batch: tuple[int, ...] = ()) -> WorldDraw:
        """``batch`` seeded realisations of this world around one target (ENU metres).

        ``field_key`` seeds the shadowing field, so draws with one key share it; ``reads_key``
        (default ``field_key``) seeds what is new at each reading: the independent shadowing
        when ``decorrelation_m`` is 0, and the dropouts."""
        reads = tuple(field_key if reads_key is None else reads_key)
        return WorldDraw(self, np.asarray(target_enu_m, dtype=float), tuple(field_key), reads,
                         batch)


class WorldDraw:
    """Realisations of a :class:`SimulatedWorld` around one target, one per batch element,
    read in turn: each call of :meth:`rssi_dbm` takes the next independent draws (the field,
    if any, stays)."""

    def __init__(self, world: SimulatedWorld, target_enu_m: FloatArray,
                 field_key: tuple[int, ...], reads_key: tuple[int, ...],
                 batch: tuple[int, ...]) -> None:
        self.world, self.target_enu_m, self.batch = world, target_enu_m, batch
        channel = world.channel
        self._reads = np.random.default_rng(list(reads_key))
        self._field = (ShadowingField.draw(np.random.default_rng(list(field_key)), batch,
                                           channel.shadowing_sigma_db, world.decorrelation_m)
                       if world.decorrelation_m > 0 else None)
        self._dropouts = (np.random.default_rng([*reads_key, DROPOUT_STREAM])
                          if world.dropout_pct > 0 else None)

    def rssi_dbm(self, receivers_enu_m: npt.ArrayLike) -> FloatArray:
        """Readings (*batch, P), dBm, at receivers (P, 3) shared by the batch or (*batch, P, 3):
        eq. (1) and the antenna, less the shadowing; NaN where lost (a dropout, or below the
        sensitivity ``channel.noise_floor_dbm``)."""
        receivers = np.asarray(receivers_enu_m, dtype=float)
        mean = self.world.mean_rssi_dbm(receivers, self.target_enu_m)
        shape = np.broadcast_shapes((*self.batch, receivers.shape[-2]), mean.shape)
        if self._field is None:
            shadow = self._reads.normal(0.0, self.world.channel.shadowing_sigma_db, size=shape)
        else:
            shadow = self._field.db(receivers)
        rssi = self.world.channel.detect(np.broadcast_to(mean, shape) - shadow)
        if self._dropouts is not None:
            rssi[self._dropouts.random(shape) < self.world.dropout_pct / 100.0] = np.nan
        return rssi
