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


def metres_per_degree(origin: GeoOrigin) -> tuple[float, float]:
    """ENU metres per degree of longitude (east) and of latitude (north) at ``origin``: the
    local linear map a page can use to place WGS84 map tiles in the ENU frame (within 0.1 m
    over a few kilometres)."""
    step = 1e-4
    east = wgs84_to_enu(origin.lat_deg, origin.lon_deg + step, origin.alt_m, origin)[0]
    north = wgs84_to_enu(origin.lat_deg + step, origin.lon_deg, origin.alt_m, origin)[1]
    return float(east) / step, float(north) / step
