"""Continuous sampling in the Monte Carlo (simulate/sampling.py) and the CRLB column of a world
that differs from the assumed model (simulate/channel_bound.py)."""

from __future__ import annotations

import csv
import dataclasses
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from companion.cli import main
from companion.config import Mission, load_mission, with_overrides
from companion.localization.binning import bin_by_travel
from companion.localization.bounds import channel_crlb_m, prefix_crlb_m
from companion.simulate import draw_ranges_m, experiments, simulate
from companion.simulate.channel_bound import anchor_correlation
from companion.simulate.monte_carlo import crlb_column_m, world_draw
from companion.simulate.output import summarize
from companion.simulate.sampling import BLOCK_READINGS, sample_path

REPO = Path(__file__).resolve().parents[2]


def realistic(**overrides: object) -> Mission:
    """missions/realistic.yaml with overrides (dotted keys)."""
    return with_overrides(load_mission(REPO / "missions/realistic.yaml"), dict(overrides))


def test_path_readings_follow_the_lawnmower_at_speed_over_rate() -> None:
    """A reading every speed / rate metres along the polyline, bins of bin_m of travel closing
    at their last reading."""
    waypoints = np.array([[0.0, 0.0, 40.0], [30.0, 0.0, 40.0], [30.0, 30.0, 40.0]])
    s = sample_path(waypoints, speed_m_s=10.0, rate_hz=20.0, bin_m=10.0, readings_per_bin=None)
    assert len(s.readings_enu_m) == 121  # 60 m at 0.5 m
    assert np.allclose(s.readings_enu_m[60], [30.0, 0.0, 40.0])
    assert np.allclose(s.readings_enu_m[-1], [30.0, 30.0, 40.0])
    assert s.counts.tolist() == [20] * 6 + [1]  # the last reading alone closes bin 6
    assert np.allclose(s.close_m, [9.5, 19.5, 29.5, 39.5, 49.5, 59.5, 60.0])
    assert np.allclose(s.bins_enu_m[0], [4.75, 0.0, 40.0])


def test_monte_carlo_bins_equal_binning_py_on_the_same_readings() -> None:
    """Every reading of the realistic survey (10,801, read in blocks of whole bins), a correlated
    field with the far readings below the sensitivity: each trial's bins are bin_by_travel's of
    its readings (ranges to the field's float32 rounding, which depends on the block read;
    positions those of every reading, as no dropout moves them)."""
    mission = realistic(**{"simulation.trials": 3, "radio.truth.dropout_pct": 0})
    spec = experiments(mission, ("ML",), ("DRL",))["fixed"]
    sampling = spec.sampling
    assert sampling is not None
    assert len(sampling.readings_enu_m) > 2 * BLOCK_READINGS
    bins = draw_ranges_m(spec, 0)  # (trials, M)
    readings = spec.channel.distance_m(world_draw(spec, 0).rssi_dbm(sampling.readings_enu_m))
    assert np.isnan(readings).any()  # the sensitivity loses some
    for trial in range(spec.trials):
        reference = bin_by_travel(sampling.readings_enu_m, readings[trial],
                                  mission.localization.bin_m)
        assert np.allclose(bins[trial, reference.index], reference.ranges_m, rtol=1e-6, atol=0)
        assert np.isnan(np.delete(bins[trial], reference.index)).all()
    every = bin_by_travel(sampling.readings_enu_m, np.ones(len(sampling.readings_enu_m)),
                          mission.localization.bin_m)
    assert np.allclose(spec.anchors_enu_m, every.positions_enu_m, rtol=0, atol=1e-9)
    assert np.array_equal(sampling.counts, every.readings)


def test_five_readings_per_bin_against_every_reading() -> None:
    """K = 5 readings per 10 m bin (--readings-per-bin 5) against all 30 of the same worlds:
    the bins' RSSI differ by about 0.6 dB RMS (sigma 7 dB), their positions by under 0.2 m, and
    ML-CH's final error by a few percent."""
    mission = realistic(**{"simulation.trials": 40, "radio.truth.dropout_pct": 0})
    every = experiments(mission, ("ML-CH",), ("DRL",))["fixed"]
    five = experiments(mission, ("ML-CH",), ("DRL",), readings_per_bin=5)["fixed"]
    assert five.sampling is not None
    assert every.sampling is not None
    assert (five.sampling.readings_per_bin, every.sampling.readings_per_bin) == (5, None)
    assert np.abs(five.anchors_enu_m - every.anchors_enu_m).max() < 0.2
    difference_db = 20.0 * np.log10(draw_ranges_m(five, 0) / draw_ranges_m(every, 0))
    rms_db = float(np.sqrt(np.nanmean(difference_db**2)))
    assert 0.2 < rms_db < 1.0
    finals = [float(simulate(s).curves[("ML-CH", "DRL")].rmse_m[0, -1]) for s in (five, every)]
    assert abs(finals[0] / finals[1] - 1.0) < 0.15


def test_sample_rate_zero_is_unchanged() -> None:
    """radio.sample_rate_hz 0 reads at the waypoints: the numbers of the code before continuous
    sampling (computed then, at commit 084b469), to 1e-12 relative (the last bits move with
    the numpy or numba release: a 2026-12 numpy changed the third value's last two digits)."""
    mission = with_overrides(load_mission(REPO / "missions/paper.yaml"), {
        "simulation.trials": 8, "simulation.grid": 3, "simulation.targets": "grid"})
    spec = experiments(mission, ("CUM", "ML"), ("DRL",))["grid"]
    assert spec.sampling is None
    r = simulate(spec)
    same = {"rel": 1e-12, "abs": 0.0}
    assert r.curves[("CUM", "DRL")].rmse_m[:, -1].tolist()[:3] == pytest.approx(
        [1.1144649147127854, 0.6356818799352525, 1.4501172925022465], **same)
    assert r.curves[("ML", "DRL")].rmse_m[:, -1].tolist()[:3] == pytest.approx(
        [0.24497610770333644, 0.20035632961602706, 0.10399490498886214], **same)
    assert float(r.curves[("CUM", "DRL")].rmse_m[4, 40]) == pytest.approx(1.2316363718155596,
                                                                           **same)
    assert r.crlb_m[:, -1].tolist()[4] == pytest.approx(0.21314367964533157, **same)
    assert {row.crlb_model for row in summarize(r, "grid", 20.0, 1.0)} == {"assumed"}


def test_continuous_realistic_run_ml_ch_beats_ml_assuming_free_space() -> None:
    """The realistic world read at 30 Hz in 10 m bins: ML assuming free space is hundreds of
    metres off at the fixed target; ML-CH, fitting PL0 and the exponent, tens."""
    mission = realistic(**{"simulation.trials": 20, "simulation.targets": "fixed"})
    spec = experiments(mission, ("ML", "ML-CH"), ("DRL",))["fixed"]
    assert spec.sampling is not None
    assert len(spec.anchors_enu_m) == 361
    r = simulate(spec)
    assert np.array_equal(r.distance_m, spec.sampling.close_m)
    ml, ml_ch = (float(r.curves[(s, "DRL")].rmse_m[0, -1]) for s in ("ML", "ML-CH"))
    assert ml_ch < 40.0 < 100.0 < ml
    assert float(r.curves[("ML-CH", "DRL")].coverage[0, -1]) == 1.0


def test_crlb_column_is_the_channel_bound_under_a_mismatched_world() -> None:
    """realistic.yaml at the waypoints: every prefix's bound is bounds.channel_crlb_m with the
    true exponent 4, sigma 7 dB and dc 30 m (PL0 and exponent unknown), not the assumed one;
    with one reading per bin, the same over the bins."""
    spec = experiments(realistic(**{"radio.sample_rate_hz": 0}), ("ML",), ("DRL",))["grid"]
    column = crlb_column_m(spec)
    wp = spec.waypoints_enu_m
    for target in (0, 12, 60):
        for n in (20, 80, 121):
            oracle = channel_crlb_m(wp[:n], spec.targets_enu_m[target], 4.0, 7.0, 30.0)
            assert column[target, n - 1] == pytest.approx(float(oracle), rel=1e-6)
    assumed = prefix_crlb_m(wp, spec.targets_enu_m, 2.0, 7.0)
    assert not np.allclose(column[:, -1], assumed[:, -1], rtol=0.02)  # not the assumed bound
    binned = experiments(realistic(), ("ML",), ("DRL",), readings_per_bin=1)["fixed"]
    bins = binned.anchors_enu_m
    oracle = channel_crlb_m(bins[:200], binned.targets_enu_m[0], 4.0, 7.0, 30.0)
    assert crlb_column_m(binned)[0, 199] == pytest.approx(float(oracle), rel=1e-6)
    rows = summarize(simulate(dataclasses.replace(binned, trials=2)), "fixed", 20.0, 1.0)
    assert {row.crlb_model for row in rows} == {"channel"}


def test_a_bin_is_as_independent_as_its_readings() -> None:
    """The bound's measurement covariance: a bin of n independent readings has variance
    sigma^2 / n; with dc = 30 m two 10 m bins on a line follow the continuous averages of
    exp(-d / dc) (x = L / dc): variance 2 (x - 1 + e^-x) / x^2 = 0.898 of sigma^2, covariance
    of neighbours (1 - e^-x)^2 / x^2 = 0.723."""
    line = np.column_stack([np.arange(0.0, 20.0, 0.25), np.zeros(80), np.zeros(80)])
    starts = np.array([0, 40])
    assert np.allclose(anchor_correlation(line, starts, 0.0), np.diag([1 / 40, 1 / 40]))
    r = anchor_correlation(line, starts, 30.0)
    x = 10.0 / 30.0
    assert r[0, 0] == pytest.approx(2 * (x - 1 + np.exp(-x)) / x**2, abs=0.005)
    assert r[1, 1] == pytest.approx(r[0, 0])
    assert r[0, 1] == pytest.approx((1 - np.exp(-x)) ** 2 / x**2, abs=0.005)


def test_active_search_samples_continuously(tmp_path: Path) -> None:
    """search.mode active with continuous sampling (missions/realistic.yaml, ML-CH) runs
    through the CLI: the active table and active_search.csv, its flight distances those of the
    bins' travel (positive, none beyond a fallback's detour and the whole survey's length)."""
    out = tmp_path / "c"
    r = subprocess.run([sys.executable, "-m", "companion.cli", "simulate",
                        "missions/realistic.yaml", "--trials", "2", "--targets", "fixed",
                        "--strategies", "ML-CH", "--references", "DRL", "--search", "active",
                        "--no-figures", "--out", str(out)], cwd=REPO, capture_output=True,
                       text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    assert "active search: primary ML-CH" in r.stdout
    with (out / "active_search.csv").open() as f:
        (row,) = list(csv.DictReader(f))
    assert float(row["lawnmower_distance_m"]) == pytest.approx(3600.0, abs=1.0)
    assert float(row["flight_distance_m"]) > 0.0
    assert np.isfinite(float(row["final_rmse_m"]))


def test_readings_per_bin_below_one_is_refused(capsys: pytest.CaptureFixture[str]) -> None:
    """--readings-per-bin 0: exit code 2 and one line naming the option."""
    assert main(["simulate", str(REPO / "missions/realistic.yaml"), "--readings-per-bin", "0",
                 "--search", "lawnmower"]) == 2
    assert capsys.readouterr().err == "ConfigError: --readings-per-bin: must be >= 1, got 0\n"
