"""sitl_stub: a MAVLink 2 multicopter simulator (PX4 or ArduPilot Copter personality) that the
real MAVSDK library connects to and flies over UDP, with simulated time and fault injection.

It imports nothing from ``companion``: the two meet only over MAVLink.
"""

from .identity import ARDUPILOT, PROFILES, PX4, AutopilotProfile
from .kinematics import GeoPoint
from .link import LinkFaults
from .sensors import BatteryConfig, GpsConfig
from .state import VehicleConfig, VehicleSnapshot
from .stub import SitlStub, StubConfig

__all__ = [
    "ARDUPILOT",
    "PROFILES",
    "PX4",
    "AutopilotProfile",
    "BatteryConfig",
    "GeoPoint",
    "GpsConfig",
    "LinkFaults",
    "SitlStub",
    "StubConfig",
    "VehicleConfig",
    "VehicleSnapshot",
]
