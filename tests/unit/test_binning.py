"""Readings binned by travel: the streaming binner and the whole-log function agree, and a
bin's anchor is the dB-domain (log range) mean of its readings."""

from __future__ import annotations

import math

import numpy as np
import pytest

from companion.localization.binning import TravelBinner, bin_by_travel


def _track(n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    steps = rng.uniform(0.0, 0.7, size=(n, 3)) * [1.0, 1.0, 0.1]
    positions = np.cumsum(steps, axis=0) + [0.0, 0.0, 40.0]
    ranges = rng.uniform(20.0, 200.0, size=n)
    ranges[rng.random(n) < 0.1] = np.nan  # dropouts
    return positions, ranges


def test_streaming_and_whole_log_give_the_same_anchors():
    positions, ranges = _track(3000)
    binner = TravelBinner(10.0)
    streamed = [b for p, r in zip(positions, ranges, strict=True) if (b := binner.add(p, r))]
    last = binner.flush()
    streamed += [last] if last else []
    whole = bin_by_travel(positions, ranges, 10.0)
    assert len(streamed) == len(whole.ranges_m) > 50
    np.testing.assert_allclose([b.position_enu_m for b in streamed], whole.positions_enu_m)
    np.testing.assert_allclose([b.range_m for b in streamed], whole.ranges_m)
    assert [b.readings for b in streamed] == whole.readings.tolist()
    assert [b.index for b in streamed] == whole.index.tolist()


def test_a_bin_is_the_log_mean_of_its_usable_readings():
    positions = np.array([[0.0, 0, 0], [1.0, 0, 0], [2.0, 0, 0], [12.0, 0, 0]])
    ranges = np.array([10.0, 1000.0, np.nan, 50.0])
    bins = bin_by_travel(positions, ranges, 10.0)
    assert bins.readings.tolist() == [2, 1]
    assert bins.ranges_m[0] == pytest.approx(math.sqrt(10.0 * 1000.0))
    np.testing.assert_allclose(bins.positions_enu_m[0], [0.5, 0, 0])
    assert bins.member.tolist() == [0, 0, 0, 1]


def test_a_bin_of_lost_readings_gives_no_anchor():
    positions = np.array([[0.0, 0, 0], [15.0, 0, 0], [25.0, 0, 0]])
    bins = bin_by_travel(positions, np.array([10.0, np.nan, 30.0]), 10.0)
    assert bins.index.tolist() == [0, 2]


def test_bin_length_must_be_positive():
    with pytest.raises(ValueError, match="bin_m"):
        TravelBinner(0.0)
