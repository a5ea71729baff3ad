"""Telemetry streams on simulated time, with SET_MESSAGE_INTERVAL and REQUEST_MESSAGE."""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Mapping

from pymavlink.dialects.v20 import ardupilotmega as mavlink

logger = logging.getLogger(__name__)

# Default stream rates in Hz of simulated time (what PX4 sends on its onboard link, roughly).
DEFAULT_RATES_HZ: Mapping[int, float] = {
    mavlink.MAVLINK_MSG_ID_HEARTBEAT: 1.0,
    mavlink.MAVLINK_MSG_ID_SYS_STATUS: 2.0,
    mavlink.MAVLINK_MSG_ID_SYSTEM_TIME: 1.0,
    mavlink.MAVLINK_MSG_ID_GPS_RAW_INT: 5.0,
    mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 10.0,
    mavlink.MAVLINK_MSG_ID_ATTITUDE: 10.0,
    mavlink.MAVLINK_MSG_ID_VFR_HUD: 4.0,
    mavlink.MAVLINK_MSG_ID_BATTERY_STATUS: 1.0,
    mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 2.0,
    mavlink.MAVLINK_MSG_ID_HOME_POSITION: 0.5,
    mavlink.MAVLINK_MSG_ID_MISSION_CURRENT: 1.0,
}
DEFAULT_MAX_WALL_RATE_HZ = 250.0

Builder = Callable[[], "mavlink.MAVLink_message | None"]


class TelemetryScheduler:
    """Sends each stream when it falls due on the simulated clock.

    Parameters
    ----------
    builders:
        Message id -> function returning the current message (None: nothing to send now).
    rates_hz:
        Initial stream rates in simulated Hz; streams not listed are off until requested.
    send:
        Sends one encoded message.
    speedup:
        Simulated seconds per wall second; with ``max_wall_rate_hz`` it caps how often a stream
        is sent per wall second (at high speedup a 10 Hz stream would otherwise be 1000 Hz).
    """

    def __init__(
        self,
        *,
        builders: Mapping[int, Builder],
        rates_hz: Mapping[int, float],
        send: Callable[[mavlink.MAVLink_message], None],
        speedup: float,
        max_wall_rate_hz: float = DEFAULT_MAX_WALL_RATE_HZ,
    ) -> None:
        self._builders = dict(builders)
        self._defaults_s = {mid: 1.0 / hz for mid, hz in rates_hz.items() if hz > 0}
        self._intervals_s: dict[int, float] = dict(self._defaults_s)
        self._next_due_s: dict[int, float] = dict.fromkeys(self._intervals_s, 0.0)
        self._send = send
        self._min_interval_s = speedup / max_wall_rate_hz

    def knows(self, msg_id: int) -> bool:
        """True if the vehicle can send message ``msg_id``."""
        return msg_id in self._builders

    def interval_us(self, msg_id: int) -> int:
        """Current interval of a stream in microseconds (-1: off, as MESSAGE_INTERVAL says)."""
        interval = self._intervals_s.get(msg_id)
        return -1 if interval is None else round(interval * 1e6)

    def set_interval(self, msg_id: int, interval_us: float, t_sim_s: float) -> int:
        """SET_MESSAGE_INTERVAL: -1 stops, 0 restores the default, > 0 is the interval in us.

        Returns the MAV_RESULT for the COMMAND_ACK.
        """
        if not self.knows(msg_id):
            return mavlink.MAV_RESULT_UNSUPPORTED
        if interval_us < 0:
            self._intervals_s.pop(msg_id, None)
            self._next_due_s.pop(msg_id, None)
        else:
            interval_s = self._defaults_s.get(msg_id) if interval_us == 0 else interval_us / 1e6
            if interval_s is None:
                return mavlink.MAV_RESULT_ACCEPTED
            self._intervals_s[msg_id] = interval_s
            self._next_due_s[msg_id] = t_sim_s
        logger.debug("stream %d interval %s us", msg_id, interval_us)
        return mavlink.MAV_RESULT_ACCEPTED

    def request(self, msg_id: int) -> int:
        """REQUEST_MESSAGE: send one now. Returns the MAV_RESULT for the COMMAND_ACK."""
        if not self.knows(msg_id):
            return mavlink.MAV_RESULT_UNSUPPORTED
        msg = self._builders[msg_id]()
        if msg is None:
            return mavlink.MAV_RESULT_TEMPORARILY_REJECTED
        self._send(msg)
        return mavlink.MAV_RESULT_ACCEPTED

    def emit_now(self, msg_id: int) -> None:
        """Send a stream's message immediately (events such as a new home position)."""
        msg = self._builders[msg_id]()
        if msg is not None:
            self._send(msg)

    def run_due(self, t_sim_s: float) -> None:
        """Send every stream due at simulated time ``t_sim_s``."""
        for msg_id, due_s in self._next_due_s.items():
            if t_sim_s < due_s:
                continue
            interval_s = max(self._intervals_s[msg_id], self._min_interval_s)
            # Keep the phase, but do not burst to catch up after a stall.
            next_due = due_s + interval_s
            self._next_due_s[msg_id] = next_due if next_due > t_sim_s else t_sim_s + interval_s
            msg = self._builders[msg_id]()
            if msg is not None:
                self._send(msg)


def wrap_pi(angle_rad: float) -> float:
    """Angle wrapped to [-pi, pi)."""
    return (angle_rad + math.pi) % (2.0 * math.pi) - math.pi
