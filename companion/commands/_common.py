"""Helpers shared by the command modules."""

from __future__ import annotations

from typing import TYPE_CHECKING

from companion.errors import ConfigError

if TYPE_CHECKING:
    from companion.config import Mission
    from companion.flight.types import Home


def parse_home(text: str) -> tuple[float, float, float]:
    """``LAT,LON,ALT`` (degrees, degrees, metres AMSL); ALT defaults to 0."""
    parts = [p.strip() for p in text.split(",")]
    try:
        values = [float(p) for p in parts]
    except ValueError:
        raise ConfigError("--home", f"expected LAT,LON,ALT in degrees and metres, got {text!r}")\
            from None
    if len(values) == 2:
        values.append(0.0)
    if len(values) != 3 or not (-90 <= values[0] <= 90 and -180 <= values[1] <= 180):
        raise ConfigError("--home", f"expected LAT,LON,ALT in degrees and metres, got {text!r}")
    return values[0], values[1], values[2]


def mission_home(mission: Mission, home_text: str | None) -> Home:
    """The vehicle home for planning without a vehicle: ``--home`` if given, else the mission's
    origin (which must then be a WGS84 point, not the vehicle's home)."""
    from companion.flight.types import Home

    o = mission.origin
    if home_text:
        lat, lon, alt = parse_home(home_text)
    elif o.home or o.lat_deg is None or o.lon_deg is None:
        raise ConfigError("--home", "the mission's origin is the vehicle's home; "
                                    "give --home LAT,LON,ALT")
    else:
        lat, lon, alt = o.lat_deg, o.lon_deg, o.alt_m
    return Home(lat_deg=lat, lon_deg=lon, alt_amsl_m=alt)
