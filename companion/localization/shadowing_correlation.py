"""Gudmundson's exponential shadowing correlation between anchors that are points or averages
over a span of travel (metres): the compiled helpers ML-CH's sandwich covariance
(:mod:`~companion.localization.ml_channel.sandwich`) and its correlogram
(:mod:`~companion.localization.ml_channel.correlogram`) share. docs/channel.md gives the model."""

from __future__ import annotations

import math

import numba
import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]

_jit = numba.njit(cache=True, error_model="numpy", nogil=True)


@numba.njit(inline="always")
def distance(a: FloatArray, b: FloatArray) -> float:
    """|a - b| of two ENU points (metres)."""
    return math.sqrt((a[0] - b[0]) ** 2 + (a[1] - b[1]) ** 2 + (a[2] - b[2]) ** 2)


@numba.njit(inline="always")
def sinhc(x: float) -> float:
    """sinh(x) / x (1 at 0)."""
    return 1.0 if x < 1e-8 else math.sinh(x) / x


@numba.njit(inline="always")
def _phi(x: float, dc: float) -> float:
    """Phi(x) = int_0^|x| (|x| - u) exp(-u / dc) du = dc^2 (exp(-|x| / dc) - 1 + |x| / dc), the
    double antiderivative of the exponential correlation (metres^2)."""
    y = abs(x) / dc
    return dc * dc * (math.expm1(-y) + y)


@_jit
def segment_covariance(h: float, span_i: float, span_j: float, dc: float) -> float:
    """The double average of exp(-|s - t| / dc) over two collinear segments of ``span_i`` and
    ``span_j`` metres (0 = a point) whose centres are ``h`` metres apart (dc > 0, metres): the
    covariance, per unit variance of the field, of the field's means over them.

    Apart (h >= (span_i + span_j) / 2) it is exp(-h / dc) sinhc(span_i / 2dc) sinhc(span_j / 2dc)
    (sinhc x = sinh x / x); overlapping, [Phi(b_i - a_j) - Phi(a_i - a_j) - Phi(b_i - b_j)
    + Phi(a_i - b_j)] / (span_i span_j) with the segments [a, b] and :func:`_phi`. One
    segment's own: 2 (dc / L)^2 (L / dc - 1 + exp(-L / dc))."""
    if h >= 0.5 * (span_i + span_j):
        return math.exp(-h / dc) * sinhc(0.5 * span_i / dc) * sinhc(0.5 * span_j / dc)
    li, lj = max(span_i, 1e-6 * dc), max(span_j, 1e-6 * dc)
    a_i, b_i, a_j, b_j = -0.5 * li, 0.5 * li, h - 0.5 * lj, h + 0.5 * lj
    return (_phi(b_i - a_j, dc) - _phi(a_i - a_j, dc) - _phi(b_i - b_j, dc)
            + _phi(a_i - b_j, dc)) / (li * lj)


@_jit
def span_factors(spans: FloatArray, index: npt.NDArray[np.int64], dc: float, own: FloatArray,
                 apart: FloatArray) -> None:
    """Per anchor ``index[k]`` of span L (metres, 0 = a point), the factors of
    :func:`anchor_correlation`: ``own[k]`` the variance factor :func:`segment_covariance`
    (0, L, L) (1 for a point), ``apart[k]`` = sinhc(L / 2dc) / sqrt(own[k])."""
    for k in range(len(index)):
        own[k] = segment_covariance(0.0, spans[index[k]], spans[index[k]], dc)
        apart[k] = sinhc(0.5 * spans[index[k]] / dc) / math.sqrt(own[k])


@numba.njit(inline="always")
def anchor_correlation(h: float, span_i: float, span_j: float, dc: float, own_i: float,
                       own_j: float, apart_i: float, apart_j: float) -> float:
    """The correlation of two anchors' shadowing means (their spans ``span_i``, ``span_j``
    metres, centres ``h`` metres apart, dc > 0 metres), with :func:`span_factors`' ``own`` and
    ``apart``: exp(-h / dc) apart_i apart_j once the segments no longer overlap, else
    :func:`segment_covariance` over sqrt(own_i own_j)."""
    if h >= 0.5 * (span_i + span_j):
        return math.exp(-h / dc) * apart_i * apart_j
    return segment_covariance(h, span_i, span_j, dc) / math.sqrt(own_i * own_j)
