"""The ``companion simulate`` job: build the experiments a mission asks for, run them, write
summary.csv, rmse_curves.csv and the figures. The CLI only parses arguments and calls
:func:`run_simulate_job`."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from companion.config import Mission
from companion.localization import REFERENCES, Reference
from companion.localization.area import AreaBox
from companion.localization.strategies import PAPER_STRATEGIES
from companion.mission import area_corners_enu_m, parallel_track_enu_m, target_grid_enu_m
from companion.simulate.active import (
    ActiveResult,
    ActiveSetup,
    check_strategy,
    simulate_active,
)
from companion.simulate.active.output import format_active_table, write_active_csv
from companion.simulate.monte_carlo import (
    SimulationResult,
    SimulationSpec,
    simulate_experiments,
    simulation_workers,
    target_chunks,
)
from companion.simulate.output import (
    SummaryRow,
    format_table,
    summarize,
    write_curves_csv,
    write_figures,
    write_summary_csv,
)
from companion.simulate.sampling import PathSampling, sample_path

DEFAULT_STRATEGIES: tuple[str, ...] = (*PAPER_STRATEGIES, "ML")
"""What ``companion simulate`` evaluates unless told otherwise (with the mission's own
``localization.strategy``): the paper's eight and ML, the estimator that reaches the CRLB. WLLS,
ML-PL0, ML-CH and HYBRID are ``--strategies all`` away; with them (ML-CH most) the paper run
takes many minutes (docs/simulate.md)."""

STREAMS = {"grid": 0, "fixed": 1}
"""Noise stream per experiment, so the fixed target and grid target 0 draw different noise."""


@dataclass(frozen=True)
class SimulateJobResult:
    """What a simulate job produced: the summary rows, the printed table and the files."""

    rows: list[SummaryRow]
    table: str
    files: list[Path]
    results: dict[str, SimulationResult]
    active: dict[str, ActiveResult]
    """The active-search results per experiment (empty unless ``search.mode`` is active)."""


def default_strategies(mission: Mission) -> tuple[str, ...]:
    """:data:`DEFAULT_STRATEGIES` and the mission's primary strategy."""
    primary = mission.localization.strategy
    return DEFAULT_STRATEGIES + (() if primary in DEFAULT_STRATEGIES else (primary,))


def path_sampling(mission: Mission, waypoints_enu_m: np.ndarray,
                  readings_per_bin: int | None = None) -> PathSampling | None:
    """The continuous readings of ``radio.sample_rate_hz`` > 0 along the survey (None at 0: one
    reading per waypoint): every reading, or ``readings_per_bin`` K evenly spaced ones per
    bin."""
    radio = mission.radio
    if radio.sample_rate_hz <= 0:
        return None
    return sample_path(waypoints_enu_m, speed_m_s=mission.flight.speed_m_s,
                       rate_hz=radio.sample_rate_hz, bin_m=mission.localization.bin_m,
                       readings_per_bin=readings_per_bin)


def experiments(mission: Mission, strategies: tuple[str, ...],
                references: tuple[Reference, ...] = REFERENCES,
                readings_per_bin: int | None = None) -> dict[str, SimulationSpec]:
    """The experiments of ``mission.simulation.targets``: "fixed", "grid" or both; with
    ``radio.sample_rate_hz`` > 0 read along the path (:func:`path_sampling`)."""
    area = mission.survey.area()
    waypoints = parallel_track_enu_m(area, mission.flight.altitude_m)
    sampling = path_sampling(mission, waypoints, readings_per_bin)
    sim = mission.simulation
    targets = {
        "fixed": np.array([mission.radio.simulated_target_enu_m], dtype=float),
        "grid": target_grid_enu_m(area, sim.grid, mission.localization.target_up_m),
    }
    chosen = ("fixed", "grid") if sim.targets == "both" else (sim.targets,)
    return {
        label: SimulationSpec(
            waypoints_enu_m=waypoints,
            targets_enu_m=targets[label],
            channel=mission.radio.channel(),
            world=mission.radio.world(),
            trials=sim.trials,
            strategies=strategies,
            references=references,
            solver=mission.solver(),
            seed=sim.seed,
            stream=STREAMS[label],
            sampling=sampling,
        )
        for label in chosen
    }


def run_simulate_job(
    mission: Mission,
    out_dir: Path,
    strategies: tuple[str, ...],
    references: tuple[Reference, ...] = REFERENCES,
    workers: int = 1,
    on_chunk: Callable[[int, int], None] | None = None,
    figures: bool = True,
    primary: str | None = None,
    readings_per_bin: int | None = None,
) -> SimulateJobResult:
    """Run the mission's experiments and write every output into ``out_dir``; with
    ``search.mode: active`` also the active search, its primary estimator ``primary`` (default
    ``localization.strategy``); ``readings_per_bin`` as :func:`path_sampling`."""
    specs = experiments(mission, strategies, references, readings_per_bin)
    if mission.search.mode == "active":
        check_strategy(primary or mission.localization.strategy)
    out_dir.mkdir(parents=True, exist_ok=True)
    chunked = simulation_workers(specs, workers)  # the active search keeps ``workers``
    total = sum(len(target_chunks(len(s.targets_enu_m), s.trials, chunked))
                for s in specs.values())
    done = 0

    def progress(_: int, __: int) -> None:
        nonlocal done
        done += 1
        if on_chunk:
            on_chunk(done, total)

    results = simulate_experiments(specs, chunked, progress)
    active = None
    if mission.search.mode == "active":
        setup = active_setup(mission, primary or mission.localization.strategy)
        total += sum(len(target_chunks(len(s.targets_enu_m))) for s in specs.values())
        active = {label: (spec, simulate_active(spec, setup, workers, progress))
                  for label, spec in specs.items()}
    loc = mission.localization
    rows = [row for label, result in results.items()
            for row in summarize(result, label, loc.threshold_m, loc.reliability_beta_m)]
    files = [out_dir / "summary.csv", out_dir / "rmse_curves.csv"]
    write_summary_csv(files[0], rows)
    write_curves_csv(files[1], results)
    if figures:
        files += write_figures(out_dir, results, loc.threshold_m)
    table = format_table(rows, loc.threshold_m)
    if active is not None:
        files.append(out_dir / "active_search.csv")
        write_active_csv(files[-1], active)
        table += "\n\n" + format_active_table(active, setup)
    return SimulateJobResult(rows, table, files, results,
                             {k: r for k, (_, r) in active.items()} if active else {})


def active_setup(mission: Mission, strategy: str, budget_m: float | None = None) -> ActiveSetup:
    """The active search of ``mission`` with primary estimator ``strategy``, home at the
    mission origin (as ``fly --sitl-stub``), the geofence ``flight.max_distance_from_home_m``,
    theta ``localization.threshold_m`` and a flight-distance budget ``budget_m`` (metres;
    None: none)."""
    check_strategy(strategy)
    area = AreaBox.from_corners(area_corners_enu_m(mission.survey.area()))
    return ActiveSetup(search=mission.search.active(), strategy=strategy, area=area,
                       altitude_m=mission.flight.altitude_m,
                       geofence_m=mission.flight.max_distance_from_home_m,
                       threshold_m=mission.localization.threshold_m, budget_m=budget_m)
