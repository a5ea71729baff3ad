"""The active search's Monte Carlo with continuous sampling (simulate/active/, its legs in
simulate/sampling.py): bins of each trial's own legs as the flight's binner makes them, the
search against the lawnmower on one world, and a re-plan outside the survey."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from companion.config import Mission, load_mission, with_overrides
from companion.localization.area import AreaBox
from companion.localization.binning import TravelBin, TravelBinner, bin_by_travel
from companion.mission import area_corners_enu_m, parallel_track_enu_m
from companion.simulate import experiments
from companion.simulate.active import run_trials, simulate_active
from companion.simulate.job import active_setup
from companion.simulate.sampling import EXACT, leg_bins, leg_readings_enu_m, path_readings_enu_m

REPO = Path(__file__).resolve().parents[2]
OUTSIDE_TARGET = (150.0, -110.0, 0.0)  # 110 m south of the 300 x 300 m survey
GEOFENCE_M = 450.0


def realistic(**overrides: object) -> Mission:
    """missions/realistic.yaml with overrides (dotted keys), the active search on."""
    return with_overrides(load_mission(REPO / "missions/realistic.yaml"),
                          {"search.mode": "active", **overrides})


def test_a_legs_bins_are_the_flights_binner_on_the_same_readings() -> None:
    """A trial's path: the lawnmower's readings (30 Hz at 10 m/s) to the last reading of a bin
    (where the Monte Carlo turns), then a leg to a pattern's waypoints. The Monte Carlo's
    bins of the leg equal what TravelBinner (the flight's, streaming every reading of the
    whole flight) closes after the turn: position, geometric-mean range and readings, lost
    readings included (a run of 100 lost readings makes no anchor)."""
    wp = parallel_track_enu_m(load_mission(REPO / "missions/realistic.yaml").survey.area(),
                              40.0)
    step, bin_m = 10.0 / 30.0, 10.0
    every = path_readings_enu_m(wp, step)
    member = bin_by_travel(every, np.ones(len(every)), bin_m, EXACT).member
    prefix = every[:int(np.flatnonzero(member == 78)[-1]) + 1]  # the turn: bin 78's last
    leg = leg_readings_enu_m(prefix, np.array([[200.0, 40.0, 40.0], [120.0, 90.0, 40.0],
                                               [160.0, 130.0, 40.0]]), step)
    rng = np.random.default_rng(7)
    ranges = np.exp(rng.normal(4.0, 0.8, len(leg)))
    ranges[rng.random(len(leg)) < 0.1] = np.nan  # dropouts
    ranges[400:500] = np.nan  # a whole bin and more lost: no anchor
    binner = TravelBinner(bin_m, EXACT)
    for p, r in zip(prefix, np.exp(rng.normal(4.0, 0.8, len(prefix))), strict=True):
        binner.add(p, float(r))
    first_leg_bin = int(binner.travel_m // bin_m) + 1
    closed: list[TravelBin] = []
    for p, r in zip(leg, ranges, strict=True):
        b = binner.add(p, float(r))
        if b is not None and b.index >= first_leg_bin:
            closed.append(b)
    last = binner.flush()
    assert last is not None
    closed.append(last)

    bins = leg_bins([prefix], [leg], ranges[None], bin_m)
    (count,) = bins.count
    assert count == len(closed) > 15
    assert np.allclose(bins.bins_enu_m[0, :count], [b.position_enu_m for b in closed],
                       rtol=0, atol=1e-9)
    assert np.allclose(bins.ranges_m[0, :count], [b.range_m for b in closed], rtol=1e-12)
    # the travel runs on from the prefix: the first bin closes about 10 m after the turn's bin
    assert first_leg_bin * bin_m <= bins.close_m[0, 0] < (first_leg_bin + 1) * bin_m
    assert np.allclose(bins.turn_enu_m[0, :count], leg[bins.turn_index[0, :count]])


def test_the_active_search_samples_continuously_against_the_lawnmower() -> None:
    """missions/realistic.yaml (30 Hz, bins of 10 m, correlated shadowing, ML-CH) with a loose
    trigger, so that trials re-plan: a result for every target, flight distances within the
    budget (the whole lawnmower's), and the lawnmower reference flown on the same worlds."""
    mission = realistic(**{"simulation.trials": 4, "simulation.targets": "fixed",
                           "search.trigger_error_m": 80.0})
    spec = experiments(mission, ("ML-CH",), ("DRL",))["fixed"]
    assert spec.sampling is not None
    budget = float(spec.distance_m[-1])
    r = run_trials(spec, active_setup(mission, "ML-CH", budget), [0])
    assert (r.trigger >= 0).mean() >= 0.5
    assert np.isfinite(r.final_enu_m).all()
    assert (r.distance_m <= budget + 1e-9).all()
    replanned = r.trigger >= 0
    # a re-planned trial ends on its own path: its flight is the travel of its last bin
    assert (r.distance_m[replanned] > spec.distance_m[r.trigger[replanned]]).all()
    # a trial that never re-planned is the lawnmower
    same = ~replanned
    assert np.array_equal(r.final_enu_m[same], r.lawnmower_enu_m[same])
    result = simulate_active(spec, active_setup(mission, "ML-CH", budget))
    assert np.isfinite(result.final_rmse_m).all()
    assert result.replanned[0] == replanned.mean()


def test_an_emitter_outside_the_survey_gets_a_pattern_outside() -> None:
    """An emitter 110 m south of the survey at 1 dB (tests/sitl/test_fly_outside.py's case,
    a 450 m geofence): every trial's ML-CH finds it outside, re-plans there, and its pattern
    lies outside the survey and inside the geofence, ending near the emitter."""
    mission = realistic(**{
        "radio.simulated_target_enu_m": OUTSIDE_TARGET, "radio.shadowing_sigma_db": 1.0,
        "radio.shadowing_decorrelation_m": 0.0, "radio.truth": {"exponent": 3.0,
                                                                 "pl0_db": 20.0},
        "radio.sample_rate_hz": 10.0, "search.trigger_error_m": 10.0,
        "flight.max_distance_from_home_m": GEOFENCE_M, "simulation.trials": 3,
        "simulation.targets": "fixed"})
    spec = experiments(mission, ("ML-CH",), ("DRL",))["fixed"]
    r = run_trials(spec, active_setup(mission, "ML-CH"), [0])
    assert (r.trigger >= 0).all()
    assert r.outside.all()
    assert not r.fell_back.any()
    area = AreaBox.from_corners(area_corners_enu_m(mission.survey.area()))
    points = r.pattern_enu_m.reshape(-1, 3)
    assert not area.contains(points).any()
    assert (np.linalg.norm(points[:, :2], axis=1) <= GEOFENCE_M + 1e-6).all()  # home: origin
    error = np.linalg.norm(r.final_enu_m - np.asarray(OUTSIDE_TARGET), axis=-1)
    assert (error < 10.0).all()
    assert (r.distance_m < 0.5 * spec.distance_m[-1]).all()
