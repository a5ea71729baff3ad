"""The state of one simulated vehicle: its configuration, what it is doing and knows at one
instant, and the services it sends through. The rooms that act on it (guidance, mode rules,
mission execution, commands) take it as their first argument; none of them is imported here.
"""

from __future__ import annotations

import enum
import logging
from collections.abc import Callable
from dataclasses import dataclass, field, fields

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from .altitude import AltitudeModel
from .identity import AutopilotProfile, Behaviour, FlightMode
from .kinematics import FlightLimits, GeoPoint, LocalFrame, PointMass, Setpoint
from .mission_items import MissionItem
from .mission_protocol import MissionServer
from .params import ParamServer
from .sensors import BatteryConfig, BatteryModel, GpsConfig, GpsModel
from .telemetry import STREAM_RATES, StreamRates, TelemetryScheduler

logger = logging.getLogger(__name__)


class RtlPhase(enum.Enum):
    """Return-to-launch: climb to the return altitude, fly home, land."""

    CLIMB = "climb"
    RETURN = "return"
    LAND = "land"


@dataclass(frozen=True, kw_only=True)
class VehicleConfig:
    """One simulated vehicle. Times are simulated seconds; ``home`` is WGS84 with AMSL altitude.

    ``streams`` are the telemetry streams it starts with (telemetry.STREAM_RATES);
    ``param_overrides`` sets autopilot parameters at boot (e.g. ``{"MPC_XY_CRUISE": 10}``).
    ``mission_check_s`` reproduces PX4 checking a new mission: for that long after an upload a
    switch to the mission mode is ACKed but not made, with a STATUSTEXT saying why.
    ``abandon_uploads`` is a fault: the first that many mission uploads are given up at their
    first item, as the autopilot does after a silent link (mission_protocol.UploadTimeouts).
    """

    profile: AutopilotProfile
    home: GeoPoint
    system_id: int = 1
    component_id: int = mavlink.MAV_COMP_ID_AUTOPILOT1
    gps: GpsConfig = field(default_factory=GpsConfig)
    battery: BatteryConfig = field(default_factory=BatteryConfig)
    home_delay_s: float = 1.0
    max_mission_items: int = 1000
    streams: StreamRates = STREAM_RATES["lite"]
    param_overrides: dict[str, float] | None = None
    seed: int = 0
    mission_check_s: float = 0.0
    abandon_uploads: int = 0


@dataclass(frozen=True, kw_only=True)
class VehicleSnapshot:
    """Ground truth at one instant (for tests; MAVLink clients see the noisy GPS)."""

    t_sim_s: float
    armed: bool
    mode: str
    lat_deg: float
    lon_deg: float
    alt_rel_m: float
    ground_speed_m_s: float
    battery_pct: float
    mission_current_seq: int
    mission_reached_seq: int


class VehicleState:
    """What one simulated vehicle is and knows at one instant, and what it sends through.

    Positions are in ``frame``: flat-earth East-North-Up metres about the configured home.
    Times are simulated seconds. Guidance, mode rules, mission execution and commands are
    functions of this state; ``Vehicle`` wires them to MAVLink messages and simulated time.
    """

    def __init__(
        self,
        config: VehicleConfig,
        *,
        mav: mavlink.MAVLink,
        send: Callable[[mavlink.MAVLink_message], None],
        time_unix_usec: Callable[[float], int],
        mission: MissionServer,
        telemetry: TelemetryScheduler,
    ) -> None:
        self.config = config
        self.profile: AutopilotProfile = config.profile
        self.mav = mav
        self.send = send
        self.time_unix_usec = time_unix_usec
        self.t_sim_s = 0.0
        self.frame = LocalFrame(config.home)
        self.body = PointMass()
        warmup_s = config.gps.warmup_s
        self.gps = GpsModel(
            config.gps,
            warmup_s=self.profile.gps_warmup_s if warmup_s is None else warmup_s,
            seed=config.seed,
        )
        self.altitude = AltitudeModel(self.profile.altitude, seed=config.seed)
        self.battery = BatteryModel(config.battery)
        self.armed = False
        self.mode: FlightMode = self.profile.mode_named(self.profile.boot_mode)
        self.home: GeoPoint | None = None
        self.target: Setpoint | None = None  # HOLD/GUIDED/TAKEOFF target
        self.speed_override_m_s: float | None = None  # DO_CHANGE_SPEED's cruise speed, m/s
        self.armed_at_s = 0.0
        self.flew_since_arming = False
        self.touchdown_at_s: float | None = None
        self.battery_failsafe_done = False
        self.rtl_phase = RtlPhase.CLIMB
        self.rtl_return_up_m = 0.0
        self.mission_current = 0
        self.mission_reached = -1
        self.mission_complete = False
        self.mission_climb_done = False
        self.leg_start_m: tuple[float, float] | None = None  # east, north where the leg began
        self.hold_until_s: float | None = None  # end of the current item's hold time
        self.mission_checked_at_s = 0.0  # a mission-mode switch waits until then
        self.params = ParamServer(
            profile=self.profile,
            mav=mav,
            send=send,
            on_changed=self._reload_limits,
            overrides=config.param_overrides,
        )
        self.limits = self._read_limits()
        self.mission = mission
        self.telemetry = telemetry

    @property
    def in_air(self) -> bool:
        """True when off the ground."""
        return not self.body.on_ground

    def snapshot(self) -> VehicleSnapshot:
        """Ground truth now."""
        geo = self.frame.to_geo(self.body.east_m, self.body.north_m, self.body.up_m)
        return VehicleSnapshot(
            t_sim_s=self.t_sim_s,
            armed=self.armed,
            mode=self.mode.name,
            lat_deg=geo.lat_deg,
            lon_deg=geo.lon_deg,
            alt_rel_m=self.body.up_m,
            ground_speed_m_s=self.body.ground_speed_m_s,
            battery_pct=self.battery.remaining_pct,
            mission_current_seq=self.mission_current,
            mission_reached_seq=self.mission_reached,
        )

    def status_text(self, text: str, severity: int = mavlink.MAV_SEVERITY_INFO) -> None:
        """Send a STATUSTEXT (truncated to the 50 characters one message holds)."""
        logger.info("sys %d: %s", self.config.system_id, text)
        self.send(self.mav.statustext_encode(severity, text[:50].encode(), 0, 0))

    def _read_limits(self) -> FlightLimits:
        values = {}
        for f in fields(FlightLimits):
            source = self.profile.limits[f.name]
            values[f.name] = (
                source.value if source.param is None else self.params[source.param] * source.to_si
            )
        return FlightLimits(**values)

    def _reload_limits(self) -> None:
        self.limits = self._read_limits()

    @property
    def cruise_speed_m_s(self) -> float:
        """Horizontal speed for missions and repositions, m/s."""
        if self.speed_override_m_s is not None:
            return self.speed_override_m_s
        return self.limits.cruise_speed_m_s

    def first_seq(self) -> int:
        """Seq of the first flyable mission item (ArduPilot's item 0 is home)."""
        return 1 if self.profile.home_at_seq0 else 0

    def flyable_items(self) -> tuple[MissionItem, ...]:
        """The mission items the vehicle flies (home excluded)."""
        return self.mission.items[self.first_seq() :]

    def reset_mission_progress(self) -> None:
        """Back to the first flyable item, nothing reached."""
        self.mission_current = self.first_seq()
        self.mission_reached = -1
        self.mission_complete = False
        self.hold_until_s = None
        self.leg_start_m = None

    @property
    def datum_amsl_m(self) -> float:
        """AMSL altitude (m) the vehicle reports for the ground at home: the configured home's
        moved by this boot's home offset (altitude.py)."""
        return self.config.home.alt_amsl_m + self.altitude.home_offset_m

    def reported_geo(self, east_m: float, north_m: float, up_m: float) -> GeoPoint:
        """A point ENU about home (m) as the vehicle reports it: AMSL on its datum."""
        geo = self.frame.to_geo(east_m, north_m, 0.0)
        return GeoPoint(
            lat_deg=geo.lat_deg, lon_deg=geo.lon_deg, alt_amsl_m=self.datum_amsl_m + up_m
        )

    def reported_position(self) -> tuple[float, float, float]:
        """Latitude, longitude (deg) and AMSL altitude (m) as the GPS reports them."""
        fix = self.gps.fix(self.t_sim_s)
        geo = self.reported_geo(
            self.body.east_m + fix.error_east_m,
            self.body.north_m + fix.error_north_m,
            self.body.up_m,
        )
        return geo.lat_deg, geo.lon_deg, geo.alt_amsl_m

    def landed_state(self) -> int:
        """MAV_LANDED_STATE now."""
        if not self.in_air:
            return mavlink.MAV_LANDED_STATE_ON_GROUND
        if self.body.v_up_m_s < -0.2 and self.mode.behaviour in (Behaviour.LAND, Behaviour.RTL):
            return mavlink.MAV_LANDED_STATE_LANDING
        if self.body.v_up_m_s > 0.2 and self.body.up_m < self.limits.takeoff_alt_m:
            return mavlink.MAV_LANDED_STATE_TAKEOFF
        return mavlink.MAV_LANDED_STATE_IN_AIR
