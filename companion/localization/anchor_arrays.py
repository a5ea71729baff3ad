"""Anchors and log ranges laid out as the compiled ML solvers take them (:mod:`ml_kernel`,
:mod:`~companion.localization.ml_channel.kernel`): anchors (ENU metres) shared by the batch
(1, S, 3) or one set per row (B, S, 3), each anchor's span (1 or B, S: the metres of travel
its reading averages, 0 = a point reading), ln of the measured ranges and 0/1 weights (B, S),
the known target altitude (B,, ENU up metres); rows B = prod(batch), every array float64,
C-contiguous and writable.

Built whole (:meth:`AnchorArrays.of`) or grown one anchor at a time (:meth:`AnchorArrays.
growing`, :meth:`AnchorArrays.add`), as the estimators do over a flight: each new reading's log
is then taken once, not at every later waypoint.
"""

from __future__ import annotations

import math
from typing import Self

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]


class AnchorArrays:
    """The arrays of a batch of ML problems (see the module docstring)."""

    def __init__(self, anchors: FloatArray, log_range: FloatArray, weight: FloatArray,
                 z_t: FloatArray, batch: tuple[int, ...], count: int) -> None:
        self._anchors, self._log_range, self._weight = anchors, log_range, weight
        self._spans = np.zeros(anchors.shape[:2])
        self.z_t, self.batch, self.count = z_t, batch, count
        self._usable = (weight[:, :count] > 0).sum(axis=1)

    @classmethod
    def of(cls, anchors_enu_m: FloatArray, ranges_m: FloatArray, target_up_m: npt.ArrayLike,
           weights: FloatArray | None = None, spans_m: FloatArray | None = None) -> Self:
        """``ranges_m`` (..., S), NaN = missing, from anchors (S, 3) or (..., S, 3); optional
        0/1 ``weights`` (..., S) leave anchors out; ``spans_m`` (S,) or as the anchors (...,
        S): the metres of travel each anchor's reading averages (a bin's
        ``TravelBins.spans_m``; None = all point readings)."""
        batch = ranges_m.shape[:-1]
        size = ranges_m.shape[-1]
        log_range, weight = log_ranges(ranges_m.reshape(-1, size))
        if weights is not None:
            weight = weight * np.broadcast_to(weights, ranges_m.shape).reshape(-1, size)
        anchors = anchors_enu_m.reshape(-1 if anchors_enu_m.ndim > 2 else 1, size, 3)
        spans = (None if spans_m is None else kernel_array(
            np.broadcast_to(np.asarray(spans_m, dtype=float), anchors.shape[:2])))
        if spans is not None and not (spans >= 0).all():
            raise ValueError("spans_m must be >= 0 metres (0 = a point reading)")
        arrays = cls(kernel_array(anchors), log_range, kernel_array(weight),
                     target_rows(target_up_m, batch), batch, size)
        if spans is not None:
            arrays._spans = spans
        return arrays

    @classmethod
    def growing(cls, batch: tuple[int, ...], target_up_m: npt.ArrayLike,
                capacity: int = 32) -> Self:
        """No anchor yet; :meth:`add` appends one shared by the batch."""
        rows = math.prod(batch)
        return cls(np.zeros((1, capacity, 3)), np.zeros((rows, capacity)),
                   np.zeros((rows, capacity)), target_rows(target_up_m, batch), batch, 0)

    def add(self, position_enu_m: FloatArray, ranges_m: FloatArray, span_m: float = 0.0
            ) -> None:
        """Append the anchor at ``position_enu_m`` (3,) with its ranges (batch), NaN = none,
        averaging ``span_m`` metres of travel (0 = a point reading) (amortised O(batch): the
        buffers double when full)."""
        if not span_m >= 0:
            raise ValueError(f"span_m must be >= 0 metres (0 = a point reading), got {span_m}")
        if self.count == self._log_range.shape[1]:
            grow = max(self.count, 1)
            self._anchors = np.concatenate([self._anchors, np.zeros((1, grow, 3))], axis=1)
            self._spans = np.concatenate([self._spans, np.zeros((1, grow))], axis=1)
            pad = np.zeros((len(self.z_t), grow))
            self._log_range = np.concatenate([self._log_range, pad], axis=1)
            self._weight = np.concatenate([self._weight, pad], axis=1)
        log_range, weight = log_ranges(np.asarray(ranges_m, dtype=float).reshape(-1, 1))
        self._anchors[0, self.count] = position_enu_m
        self._spans[0, self.count] = span_m
        self._log_range[:, self.count] = log_range[:, 0]
        self._weight[:, self.count] = weight[:, 0]
        self._usable += weight[:, 0] > 0
        self._appended()
        self.count += 1

    def _appended(self) -> None:
        """Called after anchor ``count`` is written, before ``count`` moves past it."""


def log_ranges(ranges_m: FloatArray) -> tuple[FloatArray, FloatArray]:
    """ln rho (B, S) and the weight 1 where a range is finite, 0 (and ln 1) where it is NaN."""
    weight = (~np.isnan(ranges_m)).astype(float)
    safe = np.where(weight > 0, ranges_m, 1.0)
    return kernel_array(np.log(np.maximum(safe, 1e-6))), weight


def target_rows(target_up_m: npt.ArrayLike, batch: tuple[int, ...]) -> FloatArray:
    """The target altitude per row (B,)."""
    return kernel_array(np.broadcast_to(np.asarray(target_up_m, dtype=float), batch)
                        .reshape(-1))


def kernel_array(values: npt.ArrayLike) -> FloatArray:
    """``values`` as the kernels take every array: float64, C-contiguous and writable (numba
    compiles a kernel again for each layout or a read-only array), copied only if need be."""
    return np.require(values, dtype=float, requirements=["C", "W"])
