"""The localization core: LLS (eqs. 4-8), reference rules, the paper's strategies, the
estimators beyond them (WLLS, ML, ML-PL0, HYBRID), metrics and the CRLB.

It imports nothing from the rest of the companion, nor mavsdk or matplotlib, so it can be reused
on its own.
"""

from companion.localization import estimators as estimators  # registers WLLS, ML, ...
from companion.localization import kernel_cache as kernel_cache  # drops stale numba caches
from companion.localization.fix import BatchFix, NoFix, SolverOptions
from companion.localization.lls import locate_set
from companion.localization.reference import REFERENCES, Reference
from companion.localization.strategies import (
    STRATEGIES,
    History,
    Selection,
    Strategy,
    make_strategy,
)
from companion.localization.tracker import Tracker, TrackerStep

__all__ = [
    "REFERENCES",
    "STRATEGIES",
    "BatchFix",
    "History",
    "NoFix",
    "Reference",
    "Selection",
    "SolverOptions",
    "Strategy",
    "Tracker",
    "TrackerStep",
    "locate_set",
    "make_strategy",
]
