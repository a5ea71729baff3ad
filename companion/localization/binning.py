"""Readings taken continuously along the path, aggregated into anchors per metres of travel.

Reading k belongs to bin floor(s_k / bin_m), where s_k is the distance travelled up to it
(:class:`Odometer`: horizontal, along the positions of the readings, ENU metres, counted in
steps of at least ``TRAVEL_STEP_M`` so that position noise adds nothing; a simulation, whose
positions are exact, counts every step: ``step_m=0``).
A bin's anchor is the mean position of its usable readings and their mean log range: the
dB-domain mean of eq. (1), where shadowing is Gaussian, so ``exp(mean(ln rho))`` (the
geometric mean range). Lost readings (NaN) move the travel on but enter no mean; a bin without
a usable reading gives no anchor. A bin's span is the travel its readings stand for: N usable
readings from path length p_first to p_last span (p_last - p_first) N / (N - 1) metres (each
reading a step of travel; 0 for a single reading; p the horizontal path length with every step
counted, as the dead band would shorten a bin of readings closer than a step by up to a step),
which ML-CH's covariance takes (``spans_m``) to treat a bin as the mean of the
shadowing over that stretch.

:class:`TravelBinner` does it reading by reading (a live flight: each call O(1));
:func:`bin_by_travel` does the same over a whole log at once and gives the same anchors.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

TRAVEL_STEP_M = 2.0
"""Travel is counted from one position to the next only once they are this far apart
horizontally (metres). A receiver logging at 30 Hz sees its GPS jitter by a few decimetres
between samples, vertically above all: summed as 3-D steps, 0.3 m of altitude jitter made a
3,600 m flight 6,900 m; horizontal steps alone, with 0.2 m of horizontal jitter, 6,500 m. With
this dead band that flight reads 3,589-3,686 m for horizontal jitter from 0 to 0.3 m (1 m:
3,600-4,292 m). A straight leg counts its length to within a step; corners are cut by a
fraction of one (0.3 % of that flight)."""


class Odometer:
    """Horizontal distance travelled (metres) along ENU positions given in order: a step is
    counted once the position is ``step_m`` or more from the last counted one, and that
    position becomes the next reference (a dead band: jitter about a hover adds nothing)."""

    def __init__(self, step_m: float = TRAVEL_STEP_M) -> None:
        self.step_m = step_m
        self.travel_m = 0.0
        self._east_m: float | None = None
        self._north_m = 0.0

    def add(self, east_m: float, north_m: float) -> float:
        """Take the next position; the travel up to it."""
        if self._east_m is None:
            self._east_m, self._north_m = east_m, north_m
            return self.travel_m
        step = math.hypot(east_m - self._east_m, north_m - self._north_m)
        if step >= self.step_m:
            self.travel_m += step
            self._east_m, self._north_m = east_m, north_m
        return self.travel_m


@dataclass(frozen=True)
class TravelBin:
    """One anchor: ``position_enu_m`` (3,) mean position, ``range_m`` geometric mean range,
    ``readings`` usable readings in it, ``index`` the bin number along the travel, ``span_m``
    the metres of travel its readings stand for (module docstring)."""

    index: int
    position_enu_m: tuple[float, float, float]
    range_m: float
    readings: int
    span_m: float = 0.0


@dataclass(frozen=True)
class TravelBins:
    """Every bin of a log: ``positions_enu_m`` (M, 3), ``ranges_m`` (M,), ``readings`` (M,)
    and ``index`` (M,) the bin numbers; ``member`` (N,) the bin number of each reading;
    ``spans_m`` (M,) the metres of travel each bin stands for (module docstring)."""

    positions_enu_m: FloatArray
    ranges_m: FloatArray
    readings: IntArray
    index: IntArray
    member: IntArray
    spans_m: FloatArray


class TravelBinner:
    """Streams readings into bins of ``bin_m`` metres of travel (counted in steps of at least
    ``step_m``: :class:`Odometer`)."""

    def __init__(self, bin_m: float, step_m: float = TRAVEL_STEP_M) -> None:
        if not bin_m > 0:
            raise ValueError("bin_m must be > 0")
        self.bin_m = bin_m
        self.travel_m = 0.0
        self._odometer = Odometer(step_m)
        self._path = Odometer(0.0)  # every step: the spans
        self._index = 0
        self._sum_position = np.zeros(3)
        self._sum_log_range = 0.0
        self._count = 0
        self._first_m = self._last_m = 0.0

    def add(self, position_enu_m: npt.ArrayLike, range_m: float) -> TravelBin | None:
        """Take one reading (NaN range = lost); return the bin it closed, if any."""
        position = np.asarray(position_enu_m, dtype=float)
        self.travel_m = self._odometer.add(float(position[0]), float(position[1]))
        path_m = self._path.add(float(position[0]), float(position[1]))
        index = int(self.travel_m // self.bin_m)
        closed = self.flush() if index != self._index else None
        self._index = index
        if math.isfinite(range_m) and range_m > 0:
            if self._count == 0:
                self._first_m = path_m
            self._last_m = path_m
            self._sum_position += position
            self._sum_log_range += math.log(range_m)
            self._count += 1
        return closed

    def flush(self) -> TravelBin | None:
        """Close the open bin now (the end of the flight); None if it holds no reading."""
        if self._count == 0:
            return None
        mean = self._sum_position / self._count
        out = TravelBin(self._index, (float(mean[0]), float(mean[1]), float(mean[2])),
                        math.exp(self._sum_log_range / self._count), self._count,
                        float(_span_m(self._last_m - self._first_m, self._count)))
        self._sum_position = np.zeros(3)
        self._sum_log_range = 0.0
        self._count = 0
        return out


def _span_m(extent_m: npt.ArrayLike, count: npt.ArrayLike) -> FloatArray:
    """The travel N readings from first to last ``extent_m`` apart stand for: extent N / (N - 1)
    (0 for one reading)."""
    n = np.asarray(count, dtype=float)
    return np.where(n > 1, np.asarray(extent_m, dtype=float) * n / np.maximum(n - 1, 1), 0.0)


def travel_m(positions_enu_m: npt.ArrayLike, step_m: float = TRAVEL_STEP_M) -> FloatArray:
    """Distance travelled up to each of the positions (N, 2 or 3; ENU metres) in order, as
    :class:`Odometer` counts it with ``step_m`` (N,), metres; ``step_m=0`` every step."""
    positions = np.asarray(positions_enu_m, dtype=float)
    east_north = positions.reshape(len(positions), -1)[:, :2]
    if step_m <= 0:
        steps = np.hypot(*np.diff(east_north, axis=0).T)
        return np.concatenate([[0.0], np.cumsum(steps)])
    odometer = Odometer(step_m)
    return np.array([odometer.add(e, n) for e, n in east_north.tolist()], dtype=float)


def bin_by_travel(positions_enu_m: npt.ArrayLike, ranges_m: npt.ArrayLike,
                  bin_m: float, step_m: float = TRAVEL_STEP_M) -> TravelBins:
    """Every bin of readings at ``positions_enu_m`` (N, 3) with ``ranges_m`` (N,), NaN = lost;
    the travel counted as :func:`travel_m` with ``step_m`` does."""
    if not bin_m > 0:
        raise ValueError("bin_m must be > 0")
    positions = np.asarray(positions_enu_m, dtype=float).reshape(-1, 3)
    ranges = np.asarray(ranges_m, dtype=float).reshape(-1)
    if len(positions) == 0:
        return TravelBins(np.zeros((0, 3)), np.zeros(0), np.zeros(0, dtype=np.int64),
                          np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64), np.zeros(0))
    travel = travel_m(positions, step_m)
    member = (travel // bin_m).astype(np.int64)
    usable = np.isfinite(ranges) & (ranges > 0)
    index, inverse = np.unique(member[usable], return_inverse=True)
    count = np.bincount(inverse, minlength=len(index))
    sums = np.stack([np.bincount(inverse, positions[usable, k], len(index)) for k in range(3)],
                    axis=1)
    log_sum = np.bincount(inverse, np.log(ranges[usable]), len(index))
    first = np.full(len(index), np.inf)
    last = np.full(len(index), -np.inf)
    # every step: the spans (module docstring); the travel itself when it counts every step
    path = travel if step_m <= 0 else travel_m(positions, 0.0)
    np.minimum.at(first, inverse, path[usable])
    np.maximum.at(last, inverse, path[usable])
    return TravelBins(sums / count[:, None], np.exp(log_sum / count), count.astype(np.int64),
                      index.astype(np.int64), member, _span_m(last - first, count))
