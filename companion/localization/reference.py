"""Linearisation reference selection of Section II: static (SRL) and dynamic (DRL).

SRL takes the first index of the anchor set, i.e. the earliest flown anchor (for LLS-CUM the
first point of the trajectory, as the paper's introduction puts it). DRL takes the anchor with
the smallest *measured* distance; a missing reading (NaN) is never chosen, and ties go to the
earlier anchor.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
import numpy.typing as npt

Reference = Literal["SRL", "DRL"]
REFERENCES: tuple[Reference, ...] = ("SRL", "DRL")

IntArray = npt.NDArray[np.int64]


def reference_in_set(indices: IntArray, set_ranges_m: npt.NDArray[np.float64],
                     rule: Reference) -> IntArray:
    """Position within the set of the reference anchor, by ``rule``.

    Shape (...) of the batch, or 0-d for SRL on a set (S,) shared by the batch.
    """
    if rule == "SRL":
        if indices.ndim == 1:
            return np.asarray(np.argmin(indices))  # shared by the whole batch
        keys = np.where(indices >= 0, indices, np.iinfo(np.int64).max).astype(float)
        return _argmin_last(keys)
    return _argmin_last(np.where(np.isnan(set_ranges_m), np.inf, set_ranges_m))


def _argmin_last(values: npt.NDArray[np.float64]) -> IntArray:
    """Argmin over a short last axis by comparisons (faster than np.argmin there); first wins."""
    best = np.zeros(values.shape[:-1], dtype=np.int64)
    best_value = values[..., 0]
    for k in range(1, values.shape[-1]):
        smaller = values[..., k] < best_value
        best = np.where(smaller, k, best)
        best_value = np.where(smaller, values[..., k], best_value)
    return best
