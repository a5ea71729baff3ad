"""Telemetry streams on simulated time, with SET_MESSAGE_INTERVAL and REQUEST_MESSAGE."""

from __future__ import annotations

import logging
import math
import random
from collections.abc import Callable, Mapping
from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as mavlink

logger = logging.getLogger(__name__)

# The stub's light default: rates in Hz of simulated time, each capped in wall time.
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

# PX4 v1.16 SIH on its MAVSDK/API link (UDP 14540), measured at PX4_SIM_SPEED_FACTOR=10 as
# messages per wall second over 5 s (docs/sitl_stub.md), divided by 10: Hz of simulated time.
# The streams not measured keep the light default's rates; in all about 100 messages per
# simulated second, about 1,000 per wall second at 10x, uncapped.
PX4_RATES_HZ: Mapping[int, float] = {
    **DEFAULT_RATES_HZ,
    mavlink.MAVLINK_MSG_ID_ATTITUDE: 25.0,
    mavlink.MAVLINK_MSG_ID_HIGHRES_IMU: 13.0,
    mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 12.5,
    mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: 12.0,
    mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 8.0,
    mavlink.MAVLINK_MSG_ID_ODOMETRY: 7.5,
    mavlink.MAVLINK_MSG_ID_TIMESYNC: 2.5,
    mavlink.MAVLINK_MSG_ID_ALTITUDE: 2.5,
}
CATCH_UP_S = 0.25  # a stream further behind than this (simulated s) restarts, without a burst


@dataclass(frozen=True, kw_only=True)
class StreamRates:
    """The streams a vehicle starts with: simulated Hz by message id (streams not listed are
    off until requested; SET_MESSAGE_INTERVAL 0 restores these), and the most often one stream
    is sent per wall second (Hz; None: no cap, as PX4 at any speedup)."""

    rates_hz: Mapping[int, float]
    max_wall_hz: float | None


STREAM_RATES: Mapping[str, StreamRates] = {
    "lite": StreamRates(rates_hz=DEFAULT_RATES_HZ, max_wall_hz=DEFAULT_MAX_WALL_RATE_HZ),
    "px4": StreamRates(rates_hz=PX4_RATES_HZ, max_wall_hz=None),
    # ArduPilot sends only HEARTBEAT on a new link until a client sets message intervals
    "quiet": StreamRates(rates_hz={mavlink.MAVLINK_MSG_ID_HEARTBEAT: 1.0},
                         max_wall_hz=DEFAULT_MAX_WALL_RATE_HZ),
}

Builder = Callable[[], "mavlink.MAVLink_message | None"]


class TelemetryScheduler:
    """Sends each stream when it falls due on the simulated clock.

    Parameters
    ----------
    builders:
        Message id -> function returning the current message (None: nothing to send now).
    rates:
        The initial streams and the wall-clock cap per stream.
    send:
        Sends one encoded message.
    speedup:
        Simulated seconds per wall second; with a wall cap it bounds how often a stream is sent
        per wall second (at high speedup a 10 Hz stream would otherwise be 1000 Hz).
    jitter_s:
        Message id -> the most a stream's interval is lengthened, drawn uniformly each time
        (simulated s; PX4's MISSION_CURRENT comes every 1.0-1.09 s).
    followers:
        Message id -> messages sent right after it each time it is streamed (PX4 repeats the
        last MISSION_ITEM_REACHED beside MISSION_CURRENT).
    seed:
        Seed of the jitter.
    """

    def __init__(
        self,
        *,
        builders: Mapping[int, Builder],
        rates: StreamRates,
        send: Callable[[mavlink.MAVLink_message], None],
        speedup: float,
        jitter_s: Mapping[int, float] | None = None,
        followers: Mapping[int, tuple[int, ...]] | None = None,
        seed: int = 0,
    ) -> None:
        self._builders = dict(builders)
        self._jitter_s = dict(jitter_s or {})
        self._followers = dict(followers or {})
        self._rng = random.Random(f"telemetry:{seed}")
        self._defaults_s = {mid: 1.0 / hz for mid, hz in rates.rates_hz.items() if hz > 0}
        self._intervals_s: dict[int, float] = dict(self._defaults_s)
        self._next_due_s: dict[int, float] = dict.fromkeys(self._intervals_s, 0.0)
        self._send = send
        self._min_interval_s = 0.0 if rates.max_wall_hz is None else speedup / rates.max_wall_hz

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
        """Send every stream due at simulated time ``t_sim_s``: a stream faster than the calls
        sends each message that fell due since the last call (the phase kept, the rate exact),
        but one further behind than CATCH_UP_S restarts instead of bursting."""
        for msg_id, due_s in self._next_due_s.items():
            if t_sim_s < due_s:
                continue
            interval_s = max(self._intervals_s[msg_id], self._min_interval_s)
            if t_sim_s - due_s > CATCH_UP_S:
                due_s = t_sim_s
            jitter_s = self._jitter_s.get(msg_id, 0.0)
            while due_s <= t_sim_s:
                due_s += interval_s + (self._rng.uniform(0.0, jitter_s) if jitter_s else 0.0)
                for sent_id in (msg_id, *self._followers.get(msg_id, ())):
                    msg = self._builders[sent_id]()
                    if msg is not None:
                        self._send(msg)
            self._next_due_s[msg_id] = due_s


def wrap_pi(angle_rad: float) -> float:
    """Angle wrapped to [-pi, pi)."""
    return (angle_rad + math.pi) % (2.0 * math.pi) - math.pi
