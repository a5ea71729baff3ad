"""Frames: local ENU metres about a WGS84 origin, through pymap3d (WGS84 ellipsoid).

Altitudes: the origin's ``alt_m`` and the returned ``alt_m`` are on the same datum (we use AMSL
as the autopilots report it); ENU ``up`` is metres above the origin.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
import pymap3d

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True, kw_only=True)
class GeoOrigin:
    """The WGS84 point where the local ENU frame starts."""

    lat_deg: float
    lon_deg: float
    alt_m: float = 0.0


def enu_to_wgs84(enu_m: npt.ArrayLike, origin: GeoOrigin) -> FloatArray:
    """ENU metres (..., 3) to (lat_deg, lon_deg, alt_m) (..., 3)."""
    e = np.asarray(enu_m, dtype=float)
    lat, lon, alt = pymap3d.enu2geodetic(e[..., 0], e[..., 1], e[..., 2],
                                         origin.lat_deg, origin.lon_deg, origin.alt_m)
    return np.stack([np.asarray(lat), np.asarray(lon), np.asarray(alt)], axis=-1)


def wgs84_to_enu(lat_deg: npt.ArrayLike, lon_deg: npt.ArrayLike, alt_m: npt.ArrayLike,
                 origin: GeoOrigin) -> FloatArray:
    """(lat_deg, lon_deg, alt_m) to ENU metres (..., 3) about ``origin``."""
    e, n, u = pymap3d.geodetic2enu(lat_deg, lon_deg, alt_m, origin.lat_deg, origin.lon_deg,
                                   origin.alt_m)
    return np.stack([np.asarray(e), np.asarray(n), np.asarray(u)], axis=-1)
