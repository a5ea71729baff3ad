"""Monte Carlo evaluation of the strategies (the paper's Section IV), ``companion simulate``.

* :mod:`~companion.simulate.monte_carlo`: the fixed-pattern batch over targets x trials, its
  seeded noise and its chunks of targets.
* :mod:`~companion.simulate.pool`: the chunks on worker processes; a worker that dies is one
  ``WorkerError`` line.
* :mod:`~companion.simulate.active`: the active search beside it, on the same noise.
* :mod:`~companion.simulate.job`: the experiments a mission asks for, run and written out.
* :mod:`~companion.simulate.output`, :mod:`~companion.simulate.active.output`: tables, CSV
  files and figures.
"""

from companion.simulate.job import SimulateJobResult, experiments, run_simulate_job
from companion.simulate.monte_carlo import (
    SimulationResult,
    SimulationSpec,
    draw_ranges_m,
    simulate,
)

__all__ = [
    "SimulateJobResult",
    "SimulationResult",
    "SimulationSpec",
    "draw_ranges_m",
    "experiments",
    "run_simulate_job",
    "simulate",
]
