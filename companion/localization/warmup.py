"""Compiling the estimators before a flight needs them."""

from __future__ import annotations

from companion.localization import ml, ml_channel


def warm_up() -> None:
    """Compile (on a cold numba cache, seconds) or load (tenths of a second) every compiled
    solver (ML's, ML-PL0's and ML-CH's), so that a live flight does not pay it at its first
    estimate."""
    ml.warm_up()
    ml_channel.warm_up()
