"""Value types of the flight: the autopilot family, planned waypoints, position reports, home,
mission progress; and the event log the flight's parts report through.

They carry no MAVSDK objects, so planning and analysis can use them without importing mavsdk.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass
from typing import Any, Protocol


class Autopilot(enum.Enum):
    """The autopilot family, as MAVSDK reports it."""

    PX4 = "px4"
    ARDUPILOT = "ardupilot"
    OTHER = "other"


@dataclass(frozen=True, kw_only=True)
class Waypoint:
    """A planned waypoint: WGS84 degrees, altitude in metres above home."""

    lat_deg: float
    lon_deg: float
    alt_rel_m: float


@dataclass(frozen=True, kw_only=True)
class Position:
    """A position report: WGS84 degrees, altitude AMSL and above home (metres), and the
    companion's monotonic time of arrival (seconds)."""

    lat_deg: float
    lon_deg: float
    alt_amsl_m: float
    alt_rel_m: float
    t_mono_s: float


@dataclass(frozen=True, kw_only=True)
class Home:
    """The vehicle's home: WGS84 degrees and altitude AMSL (metres)."""

    lat_deg: float
    lon_deg: float
    alt_amsl_m: float


@dataclass(frozen=True, kw_only=True)
class MissionState:
    """Survey progress: ``reached`` waypoints of ``total`` are behind the vehicle."""

    reached: int
    total: int


class EventLog(Protocol):
    """Logs a flight event: its name and JSON-ready details."""

    def __call__(self, name: str, **detail: Any) -> None: ...
