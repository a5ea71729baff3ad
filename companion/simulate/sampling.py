"""Continuous sampling in the Monte Carlo (``radio.sample_rate_hz`` > 0): readings along the
flown path, binned per ``localization.bin_m`` metres of travel as ``companion fly`` bins them.

The path is the lawnmower polyline from the first waypoint to the last, flown at
``flight.speed_m_s``; a reading is taken every speed / rate metres of it (the flight's reader
runs from the first arrival to the last). Bins are those of
:func:`companion.localization.binning.bin_by_travel` over the reading positions: reading k
belongs to bin floor(s_k / bin_m), s_k the travel along the readings, every step of it
counted (``EXACT``: a simulated position has no noise for the flight's dead band to remove, so
a bin closes up to a metre later in flight). A bin's range is the
geometric mean of its kept readings' ranges (the dB-mean RSSI through eq. 1), NaN when every
reading in it is lost.

One difference from a flight, for the batch (docs/sampling.md, "Continuous sampling in the
Monte Carlo"): a bin's position is the mean position of the readings taken in it, kept or lost,
so that the trials of a batch share their anchors (the flight's is the mean of the kept ones:
with 10 % dropouts about 0.2 m away in a 10 m bin). On request (``readings_per_bin`` = K) only
K evenly spaced readings of each bin are read (a reading of a correlated world costs a 128-term
field evaluation per trial); the bins are still those of every reading.

The active search (:mod:`~companion.simulate.active`) flies each trial's own path after its
re-plan: :func:`leg_readings_enu_m` places the readings of a leg that continues a trial's
readings so far, and :func:`leg_bins` bins them as the flight's one binner does over the
whole flight (the travel runs on from the prefix; a bin's position is the mean of its kept
readings, as in a flight).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from companion.channel import PathLossModel
from companion.localization.binning import TravelBins, bin_by_travel, travel_m
from companion.mission import flight_distance_m
from companion.world import WorldDraw

FloatArray = npt.NDArray[np.float64]

EXACT = 0.0
"""The travel's dead band here (:class:`~companion.localization.binning.Odometer`): none, the
positions are exact."""
IntArray = npt.NDArray[np.int64]

BLOCK_READINGS = 4096
"""Readings evaluated at once per target (whole bins), so a batch's memory stays bounded."""


@dataclass(frozen=True, kw_only=True)
class PathSampling:
    """The readings the Monte Carlo takes and the bins they form, shared by every trial.

    ``readings_enu_m`` (R, 3) are the positions read (ENU metres), in flight order;
    ``starts`` (M,) the index of each bin's first reading in them and ``counts`` (M,) its
    readings; ``bins_enu_m`` (M, 3) each bin's mean read position (the anchor);
    ``close_m`` (M,) the travel at each bin's last reading of the whole path (every reading,
    whatever ``readings_per_bin``), metres; ``step_m`` the spacing of the readings along the
    path; ``bin_m`` the bins' metres of travel; ``readings_per_bin`` K, or None for every
    reading."""

    readings_enu_m: FloatArray
    starts: IntArray
    counts: IntArray
    bins_enu_m: FloatArray
    close_m: FloatArray
    step_m: float
    bin_m: float
    readings_per_bin: int | None

    def bin_ranges_m(self, ranges_m: FloatArray) -> FloatArray:
        """Bins (..., M) of ranges (..., R) at :attr:`readings_enu_m` (NaN = lost)."""
        return geometric_bins_m(ranges_m, self.starts)

    def read_bins_m(self, draw: WorldDraw, channel: PathLossModel) -> FloatArray:
        """The bins' ranges (*batch, M), metres: the world's readings at every read position
        (in blocks of whole bins, :data:`BLOCK_READINGS`), inverted with the assumed eq. (1)
        ``channel`` and binned."""
        out = []
        ends = self.starts + self.counts
        first = 0
        while first < len(self.starts):
            last = int(np.searchsorted(ends, self.starts[first] + BLOCK_READINGS, side="right"))
            last = max(last, first + 1)
            a, b = int(self.starts[first]), int(ends[last - 1])
            ranges = channel.distance_m(draw.rssi_dbm(self.readings_enu_m[a:b]))
            out.append(geometric_bins_m(ranges, self.starts[first:last] - a))
            first = last
        return np.concatenate(out, axis=-1)


def geometric_bins_m(ranges_m: FloatArray, starts: IntArray) -> FloatArray:
    """Bins (..., M) of ranges (..., R) (NaN = lost) whose bin m is readings
    ``starts[m]`` up to the next start: the geometric mean of each bin's kept ranges (the
    dB-mean of their RSSI through eq. 1), NaN where it has none."""
    kept = np.isfinite(ranges_m) & (ranges_m > 0)
    logs = np.log(np.where(kept, ranges_m, 1.0))
    sums = np.add.reduceat(np.where(kept, logs, 0.0), starts, axis=-1)
    count = np.add.reduceat(kept.astype(np.int64), starts, axis=-1)
    return np.where(count > 0, np.exp(sums / np.maximum(count, 1)), np.nan)


def path_readings_enu_m(waypoints_enu_m: FloatArray, step_m: float) -> FloatArray:
    """Positions (R, 3) every ``step_m`` metres along the polyline of the waypoints (ENU
    metres), from the first waypoint; the last reading is within ``step_m`` of the last."""
    arc = flight_distance_m(waypoints_enu_m)
    s = np.arange(math.floor(arc[-1] / step_m + 1e-9) + 1) * step_m
    return np.column_stack([np.interp(s, arc, waypoints_enu_m[:, k]) for k in range(3)])


def sample_path(waypoints_enu_m: FloatArray, *, speed_m_s: float, rate_hz: float, bin_m: float,
                readings_per_bin: int | None) -> PathSampling:
    """The readings and bins of the survey flown at ``speed_m_s`` with ``rate_hz`` readings a
    second in bins of ``bin_m`` metres; ``readings_per_bin`` K reads K evenly spaced readings
    of each bin (all of a bin with fewer), None every reading."""
    step = speed_m_s / rate_hz
    every = path_readings_enu_m(waypoints_enu_m, step)
    bins = bin_by_travel(every, np.ones(len(every)), bin_m, EXACT)
    starts = np.searchsorted(bins.member, bins.index).astype(np.int64)
    counts = bins.readings
    close = travel_m(every, EXACT)[starts + counts - 1]
    if readings_per_bin is None:
        return PathSampling(readings_enu_m=every, starts=starts, counts=counts,
                            bins_enu_m=bins.positions_enu_m, close_m=close, step_m=step,
                            bin_m=bin_m, readings_per_bin=None)
    if readings_per_bin < 1:
        raise ValueError(f"readings_per_bin must be >= 1, got {readings_per_bin}")
    taken = np.minimum(counts, readings_per_bin)
    owner = np.repeat(np.arange(len(counts)), taken)
    j = np.arange(int(taken.sum())) - np.repeat(np.cumsum(taken) - taken, taken)
    # reading j of K sits at the middle of the j-th of K equal parts of the bin's readings
    index = starts[owner] + ((j + 0.5) * counts[owner] / taken[owner]).astype(np.int64)
    chosen = every[index]
    new_starts = (np.cumsum(taken) - taken).astype(np.int64)
    means = np.add.reduceat(chosen, new_starts, axis=0) / taken[:, None]
    return PathSampling(readings_enu_m=chosen, starts=new_starts, counts=taken.astype(np.int64),
                        bins_enu_m=means, close_m=close, step_m=step, bin_m=bin_m,
                        readings_per_bin=readings_per_bin)


@dataclass(frozen=True, kw_only=True)
class LegBins:
    """The bins of each trial's leg, padded to the longest: ``bins_enu_m`` (B, L, 3) the
    anchors (mean position of a bin's kept readings, ENU metres), ``ranges_m`` (B, L) their
    geometric-mean ranges, ``close_m`` (B, L) the travel at each bin's last reading (kept or
    lost), ``turn_enu_m`` (B, L, 3) that reading's position (where the vehicle is when the
    bin closes) and ``turn_index`` (B, L) its index among the leg's readings; ``count`` (B,)
    the bins of each leg; padding is NaN (-1 in ``turn_index``)."""

    bins_enu_m: FloatArray
    ranges_m: FloatArray
    close_m: FloatArray
    turn_enu_m: FloatArray
    turn_index: IntArray
    count: IntArray


def leg_readings_enu_m(prefix_enu_m: FloatArray, leg_enu_m: FloatArray,
                       step_m: float) -> FloatArray:
    """The readings (P, 3) of a leg flown on from the last reading of ``prefix_enu_m`` (R, 3)
    through the waypoints ``leg_enu_m`` (W, 3), every ``step_m`` metres along it (ENU
    metres; the first lies ``step_m`` past the prefix's last reading)."""
    path = np.vstack([prefix_enu_m[-1:], leg_enu_m])
    return path_readings_enu_m(path, step_m)[1:]


def leg_bins(prefixes_enu_m: Sequence[FloatArray], legs_enu_m: Sequence[FloatArray],
             ranges_m: FloatArray, bin_m: float) -> LegBins:
    """Per trial b, the bins of the readings ``legs_enu_m[b]`` (P_b, 3) with ``ranges_m[b,
    :P_b]`` (NaN = lost) taken after the readings ``prefixes_enu_m[b]`` (the trial's path so
    far): :func:`~companion.localization.binning.bin_by_travel` over the whole sequence, the
    prefix's ranges left out, so the travel and the bin numbers run on from the prefix (a
    bin the prefix left open is closed by the turn; only the leg's readings fill a bin).
    A per-trial loop (one ``bin_by_travel`` of the trial's readings, about 1 ms for 10,000)."""
    out: list[tuple[TravelBins, FloatArray, IntArray]] = []
    for prefix, leg, ranges in zip(prefixes_enu_m, legs_enu_m, ranges_m, strict=True):
        positions = np.vstack([prefix, leg])
        read = np.concatenate([np.full(len(prefix), np.nan), ranges[:len(leg)]])
        bins = bin_by_travel(positions, read, bin_m, EXACT)
        last = np.searchsorted(bins.member, bins.index, side="right") - 1
        out.append((bins, travel_m(positions, EXACT)[last], last - len(prefix)))
    width = max((len(b.ranges_m) for b, _, _ in out), default=0)
    shape = (len(out), width)
    anchors, close = np.full((*shape, 3), np.nan), np.full(shape, np.nan)
    ranges_out, turn = np.full(shape, np.nan), np.full((*shape, 3), np.nan)
    index = np.full(shape, -1, dtype=np.int64)
    count = np.zeros(len(out), dtype=np.int64)
    for b, (bins, closes, lasts) in enumerate(out):
        m = len(bins.ranges_m)
        anchors[b, :m], ranges_out[b, :m] = bins.positions_enu_m, bins.ranges_m
        close[b, :m], index[b, :m], count[b] = closes, lasts, m
        turn[b, :m] = legs_enu_m[b][lasts]
    return LegBins(bins_enu_m=anchors, ranges_m=ranges_out, close_m=close, turn_enu_m=turn,
                   turn_index=index, count=count)
