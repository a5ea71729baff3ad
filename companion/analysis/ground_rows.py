"""Which rows of an imported log the receiver wrote on the ground, before take-off and after
landing: they are not flight, and readings at the take-off point would enter the fit.

A log starts on the ground when its first row is more than ``GROUNDED_BELOW_M`` under its
cruise (the 90th percentile of its altitudes); its ground rows are then every row up to the
first one more than ``AIRBORNE_ABOVE_M`` above that first row. The same backwards from the
last row. A log that starts and ends in the air, or a flat one (a ground vehicle, a mast),
loses nothing; a dip in the middle of a flight is flight.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

AIRBORNE_ABOVE_M = 2.0
"""Metres above the first (last) row's altitude at which the vehicle is in the air: above GPS
altitude noise (a few decimetres), below any survey height."""
GROUNDED_BELOW_M = 5.0
"""A first (last) row this many metres or more under the cruise altitude is on the ground."""
CRUISE_PERCENTILE = 90.0


def ground_rows(alt_m: npt.ArrayLike) -> npt.NDArray[np.bool_]:
    """Per row (N,), whether it was logged on the ground, from the altitudes in time order
    (metres, any datum; module docstring)."""
    alt = np.asarray(alt_m, dtype=float).reshape(-1)
    ground = np.zeros(len(alt), dtype=bool)
    if len(alt) == 0:
        return ground
    cruise_m = float(np.percentile(alt, CRUISE_PERCENTILE))
    for end in (slice(None), slice(None, None, -1)):  # from the start, then from the end
        rows, marks = alt[end], ground[end]
        if cruise_m - rows[0] > GROUNDED_BELOW_M:
            airborne = np.flatnonzero(rows > rows[0] + AIRBORNE_ABOVE_M)
            marks[:airborne[0] if len(airborne) else len(rows)] = True
    return ground
