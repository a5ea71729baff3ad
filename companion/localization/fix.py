"""What every estimator returns and is told: a batch of fixes, why one has none, and the
options that decide how weak geometry and the survey area are treated.

Positions are local ENU metres (east, north, up). The LLS solver of eqs. (4)-(8)
(:mod:`companion.localization.lls`) and the estimators beyond it (WLLS, ML, ML-PL0, ML-CH,
HYBRID) all report through these types.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum
from typing import Literal

import numpy as np
import numpy.typing as npt

from companion.localization.area import AreaBox

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

Degenerate = Literal["no_fix", "min_norm"]
"""How eq. (8) treats a collinear set: no fix, or the paper-literal minimum-norm estimate."""


class NoFix(IntEnum):
    """Why an estimate has no fix; ``FIX`` (0) means it has one."""

    FIX = 0
    TOO_FEW_ANCHORS = 1
    COLLINEAR = 2
    MISSING_READING = 3
    CHANNEL_UNIDENTIFIED = 4
    """The channel (exponent and PL0) cannot be told apart from the range: the anchors' distances
    to the estimate are all alike, or the fitted exponent is not positive (ML-CH)."""


@dataclass(frozen=True, kw_only=True)
class SolverOptions:
    """How eq. (8) treats weak geometry.

    ``min_anchor_spread_m``: sets spreading less than this from a line (metres) are collinear.
    ``degenerate``: ``"no_fix"`` (default) or ``"min_norm"`` (paper-literal pseudo-inverse).
    ``area``: the survey rectangle the target is known to lie in, or None. The LLS strategies
    ignore it; the estimators of :mod:`companion.localization.estimators` clip to it and use it
    to pick the side of a straight row of anchors.
    ``decorrelation_m``: Gudmundson's decorrelation distance of the shadowing that ML-CH's
    covariance assumes (metres); None estimates it from the fit's residuals.
    ``anchor_span_m``: the metres of travel each anchor's reading averages (``localization.bin_m``
    with continuous sampling; 0 = point readings at waypoints), which ML-CH's covariance takes.
    """

    min_anchor_spread_m: float = 2.0
    degenerate: Degenerate = "no_fix"
    area: AreaBox | None = None
    decorrelation_m: float | None = None
    anchor_span_m: float = 0.0


@dataclass(frozen=True)
class BatchFix:
    """Estimates of a batch: ``position_enu_m`` (..., 3) is NaN where ``no_fix`` (...) != 0."""

    position_enu_m: FloatArray
    no_fix: IntArray
    spread_m: FloatArray

    @property
    def ok(self) -> npt.NDArray[np.bool_]:
        """True where the estimate is a fix."""
        return self.no_fix == NoFix.FIX
