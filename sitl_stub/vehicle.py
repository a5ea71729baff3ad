"""The vehicle: its state (state.py) wired to MAVLink messages and to simulated time.

One ``Vehicle`` is driven by ``step(dt_s)`` on simulated time and ``handle(msg)`` for every
message that reaches it; it sends through the ``send`` function it is given. What it does is in
the rooms it routes to: commands.py, mode_rules.py (arming, modes, failsafes),
mission_execution.py, guidance.py (land, RTL, go-to) and messages.py (telemetry).
"""

from __future__ import annotations

import functools
import logging
from collections.abc import Callable

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from .commands import on_command_int, on_command_long
from .guidance import ALT_ACCEPT_M, go_to, land_setpoint, rtl_setpoint
from .identity import Behaviour
from .kinematics import Setpoint
from .messages import BUILDERS
from .mission_execution import home_item, mission_setpoint, on_mission_changed, set_mission_current
from .mission_items import AMSL_FRAMES
from .mission_protocol import MissionServer
from .mode_rules import failsafes, request_mode
from .state import VehicleConfig, VehicleState
from .telemetry import DEFAULT_RATES_HZ, TelemetryScheduler

logger = logging.getLogger(__name__)


class Vehicle(VehicleState):
    """A PX4- or ArduPilot-like multicopter behind a MAVLink link."""

    def __init__(
        self,
        config: VehicleConfig,
        *,
        mav: mavlink.MAVLink,
        send: Callable[[mavlink.MAVLink_message], None],
        time_unix_usec: Callable[[float], int],
        speedup: float = 1.0,
    ) -> None:
        profile = config.profile
        super().__init__(
            config,
            mav=mav,
            send=send,
            time_unix_usec=time_unix_usec,
            mission=MissionServer(
                mav=mav,
                send=send,
                request_with_float=profile.request_with_float,
                timeouts=profile.upload_timeouts,
                home_item=functools.partial(home_item, self) if profile.home_at_seq0 else None,
                on_changed=functools.partial(on_mission_changed, self),
                on_set_current=functools.partial(set_mission_current, self),
                max_items=config.max_mission_items,
                abandon_uploads=config.abandon_uploads,
            ),
            telemetry=TelemetryScheduler(
                builders={
                    msg_id: functools.partial(build, self, mav)
                    for msg_id, build in BUILDERS.items()
                },
                rates=config.streams,
                send=send,
                speedup=speedup,
                jitter_s=profile.stream_jitter_s,
                followers=profile.stream_followers,
                seed=config.seed,
            ),
        )
        self._handlers: dict[int, Callable[[mavlink.MAVLink_message], None]] = {
            mavlink.MAVLINK_MSG_ID_COMMAND_LONG: functools.partial(on_command_long, self),
            mavlink.MAVLINK_MSG_ID_COMMAND_INT: functools.partial(on_command_int, self),
            mavlink.MAVLINK_MSG_ID_SET_MODE: self._on_set_mode_msg,
            mavlink.MAVLINK_MSG_ID_SET_POSITION_TARGET_GLOBAL_INT: self._on_position_target,
            mavlink.MAVLINK_MSG_ID_TIMESYNC: self._on_timesync,
            mavlink.MAVLINK_MSG_ID_REQUEST_DATA_STREAM: self._on_request_data_stream,
        }
        for msg_id in self.mission.message_ids:
            self._handlers[msg_id] = self.mission.handle
        for msg_id in self.params.message_ids:
            self._handlers[msg_id] = self.params.handle
        self._ignored_ids: set[int] = set()

    # -- messages -----------------------------------------------------------------------------

    def handle(self, msg: mavlink.MAVLink_message) -> None:
        """Process one received message (ignored if addressed to another system)."""
        target = getattr(msg, "target_system", 0)
        if target not in (0, self.config.system_id):
            return
        handler = self._handlers.get(msg.get_msgId())
        if handler is not None:
            handler(msg)
        elif msg.get_msgId() not in self._ignored_ids:
            self._ignored_ids.add(msg.get_msgId())
            logger.debug("sys %d ignores %s", self.config.system_id, msg.get_type())

    def _on_set_mode_msg(self, msg: mavlink.MAVLink_message) -> None:
        custom = msg.custom_mode
        mode = self.profile.mode_for_custom(custom)
        if mode is None:
            logger.info("SET_MODE to unknown custom mode %d", custom)
            return
        request_mode(self, mode)

    def _on_position_target(self, msg: mavlink.MAVLink_message) -> None:
        # ArduPilot follows setpoints in GUIDED; PX4 only in OFFBOARD, which is not simulated.
        if self.mode.behaviour is not Behaviour.GUIDED:
            logger.info("SET_POSITION_TARGET_GLOBAL_INT ignored in %s", self.mode.name)
            return
        if msg.type_mask & 0b111:
            return  # position ignored: velocity/acceleration targets are not simulated
        alt_amsl = msg.alt if msg.coordinate_frame in AMSL_FRAMES else None
        go_to(self, msg.lat_int / 1e7, msg.lon_int / 1e7, msg.alt, alt_amsl, speed_m_s=None)

    def _on_timesync(self, msg: mavlink.MAVLink_message) -> None:
        if msg.tc1 == 0:
            self.send(self.mav.timesync_encode(int(self.t_sim_s * 1e9), msg.ts1))

    def _on_request_data_stream(self, msg: mavlink.MAVLink_message) -> None:
        # ArduPilot's legacy stream request: any stream on -> every default stream on.
        interval_us = 1e6 / msg.req_message_rate if msg.req_message_rate > 0 else 0
        for msg_id in DEFAULT_RATES_HZ:
            self.telemetry.set_interval(msg_id, interval_us if msg.start_stop else -1, self.t_sim_s)

    # -- simulation step ----------------------------------------------------------------------

    def _setpoint(self) -> Setpoint | None:
        behaviour = self.mode.behaviour
        if not self.armed:
            return None
        if behaviour is Behaviour.MISSION:
            return mission_setpoint(self)
        if behaviour is Behaviour.RTL:
            return rtl_setpoint(self)
        if behaviour is Behaviour.LAND:
            return land_setpoint(self, None)
        if (
            behaviour is Behaviour.TAKEOFF
            and self.target is not None
            and (self.body.up_m >= self.target.up_m - ALT_ACCEPT_M / 2)
        ):
            self.mode = self.profile.mode_named(self.profile.hold_mode)
        return self.target

    def step(self, dt_s: float) -> None:
        """Advance the vehicle ``dt_s`` simulated seconds and send the streams that fall due."""
        self.t_sim_s += dt_s
        self.gps.step(dt_s)
        self.altitude.step(dt_s)
        self.battery.step(dt_s, self.armed)
        self._update_home()
        was_in_air = self.in_air
        setpoint = self._setpoint()
        self.body.step(dt_s, self.altitude.held(setpoint), self.limits)
        if self.in_air:
            self.flew_since_arming = True
            self.touchdown_at_s = None
        elif was_in_air:
            self.touchdown_at_s = self.t_sim_s
            if self.mode.behaviour in (Behaviour.LAND, Behaviour.RTL):
                self.status_text(self.profile.texts.landed)
        failsafes(self, setpoint)
        self.telemetry.run_due(self.t_sim_s)

    def _update_home(self) -> None:
        if self.home is not None:
            return
        fix = self.gps.fix(self.t_sim_s)
        if fix.has_3d_fix and self.t_sim_s >= self.gps.warmup_s + self.config.home_delay_s:
            self.home = self.reported_geo(0.0, 0.0, 0.0)
            logger.info("sys %d home set", self.config.system_id)
            self.telemetry.emit_now(mavlink.MAVLINK_MSG_ID_HOME_POSITION)
