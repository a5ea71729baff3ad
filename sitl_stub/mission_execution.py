"""Flying the stored mission: stepping through its items, holds and fly-through corners, and
MISSION_ITEM_REACHED / MISSION_CURRENT as items complete. The mission protocol that stores the
items is mission_protocol.py (their fields: mission_items.py).

Positions are in the vehicle's frame: flat-earth East-North-Up metres about the configured home.
Each waypoint is flown along the line from where its leg began (the previous waypoint, or where
the vehicle was when the leg started) and passed at the corner speed of the next turn
(corners.py). ArduPilot tells progress as it happens; PX4 sends MISSION_ITEM_REACHED at once
but the new current item only with its 1 Hz MISSION_CURRENT stream, so a client learns of an
arrival up to 1 s of simulated time late.
"""

from __future__ import annotations

import math

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from .corners import corner_speed_m_s
from .guidance import ALT_ACCEPT_M, land_setpoint, rtl_setpoint
from .identity import Behaviour
from .kinematics import Setpoint
from .mission_items import NAV_COMMANDS, MissionItem
from .mode_rules import enter
from .state import RtlPhase, VehicleState

_FLOWN_TO = frozenset(
    {
        mavlink.MAV_CMD_NAV_WAYPOINT,
        mavlink.MAV_CMD_NAV_LOITER_TIME,
        mavlink.MAV_CMD_NAV_LOITER_UNLIM,
    }
)
"""The items flown to along a leg (takeoff, land and return move on the spot or home)."""


def home_item(v: VehicleState) -> MissionItem:
    """ArduPilot's mission item 0: home (AMSL), or the configured home before it is set."""
    home = v.home or v.config.home
    return MissionItem(
        seq=0,
        frame=mavlink.MAV_FRAME_GLOBAL,
        command=mavlink.MAV_CMD_NAV_WAYPOINT,
        current=0,
        autocontinue=1,
        param1=0.0,
        param2=0.0,
        param3=0.0,
        param4=0.0,
        x=round(home.lat_deg * 1e7),
        y=round(home.lon_deg * 1e7),
        z=home.alt_amsl_m,
    )


def on_mission_changed(v: VehicleState, _items: tuple[MissionItem, ...]) -> None:
    """A new mission (upload or clear): start over, leave the mission mode for hold."""
    v.mission_checked_at_s = v.t_sim_s + v.config.mission_check_s
    v.reset_mission_progress()
    v.speed_override_m_s = None
    if v.mode.behaviour is Behaviour.MISSION:
        enter(v, v.profile.mode_named(v.profile.hold_mode))
    v.telemetry.emit_now(mavlink.MAVLINK_MSG_ID_MISSION_CURRENT)


def set_mission_current(v: VehicleState, seq: int) -> bool:
    """Continue the mission at ``seq``; False if there is no such item."""
    if not 0 <= seq < len(v.mission.items):
        return False
    v.mission_current = max(seq, v.first_seq())
    v.mission_complete = False
    v.hold_until_s = None
    v.leg_start_m = None
    v.telemetry.emit_now(mavlink.MAVLINK_MSG_ID_MISSION_CURRENT)
    return True


def _item_enu(v: VehicleState, item: MissionItem) -> tuple[float, float, float]:
    """ENU (m about home) of a positional item; lat/lon 0 means "here"."""
    if (item.x, item.y) == (0, 0):
        east, north = v.body.east_m, v.body.north_m
    else:
        east, north, _ = v.frame.to_enu(item.lat_deg, item.lon_deg, 0.0)
    up = item.z - v.datum_amsl_m if item.alt_is_amsl else item.z
    return east, north, up


def _next_nav_enu(v: VehicleState, after_seq: int) -> tuple[float, float, float] | None:
    for item in v.mission.items[after_seq + 1 :]:
        if item.command == mavlink.MAV_CMD_NAV_WAYPOINT:
            return _item_enu(v, item)
        if item.command in NAV_COMMANDS:
            return None
    return None


def _leg_start_m(v: VehicleState) -> tuple[float, float]:
    """Where the current leg began (east, north m): set when the previous waypoint was
    reached, else here and now."""
    if v.leg_start_m is None:
        v.leg_start_m = (v.body.east_m, v.body.north_m)
    return v.leg_start_m


def _exit_speed_m_s(
    v: VehicleState, item: MissionItem, here_m: tuple[float, float], radius_m: float
) -> float:
    """Speed to pass waypoint ``item`` at ``here_m`` (east, north m): the corner speed of the
    turn onto the next leg; zero where it stops (a hold, no next waypoint)."""
    if item.command != mavlink.MAV_CMD_NAV_WAYPOINT or item.param1 > 0:
        return 0.0
    nxt = _next_nav_enu(v, item.seq)
    if nxt is None:
        return 0.0
    start_e, start_n = _leg_start_m(v)
    return corner_speed_m_s(
        (here_m[0] - start_e, here_m[1] - start_n),
        (nxt[0] - here_m[0], nxt[1] - here_m[1]),
        radius_m,
        v.limits.trajectory_accel_m_s2,
        v.cruise_speed_m_s,
    )


def mission_setpoint(v: VehicleState) -> Setpoint | None:
    """Setpoint for the current mission item, advancing past completed ones."""
    items = v.mission.items
    # Non-positional items complete at once; a bounded loop walks past them.
    for _ in range(len(items) + 1):
        if v.mission_complete or v.mission_current >= len(items):
            return _mission_end(v)
        item = items[v.mission_current]
        setpoint = _execute_item(v, item)
        if setpoint is not None:
            return setpoint
    return None


def _mission_end(v: VehicleState) -> Setpoint | None:
    if not v.mission_complete:
        v.mission_complete = True
        v.status_text(v.profile.texts.mission_finished)
        if v.profile.announces_progress_at_once:
            v.telemetry.emit_now(mavlink.MAVLINK_MSG_ID_MISSION_CURRENT)
        v.target = Setpoint(
            east_m=v.body.east_m,
            north_m=v.body.north_m,
            up_m=v.body.up_m,
            speed_m_s=v.cruise_speed_m_s,
        )
        if v.profile.hold_after_mission:  # PX4: "Mission finished, loitering" in AUTO.LOITER
            enter(v, v.profile.mode_named(v.profile.hold_mode))
    return v.target if v.in_air else None


def _item_done(v: VehicleState, item: MissionItem) -> None:
    at_once = v.profile.announces_progress_at_once
    if at_once:  # a fresh position first, so a client sees where the vehicle was
        v.telemetry.emit_now(mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT)
    v.send(v.mav.mission_item_reached_encode(item.seq))
    v.mission_reached = item.seq
    v.hold_until_s = None
    v.rtl_phase = RtlPhase.CLIMB  # a NAV_RETURN_TO_LAUNCH item starts from the top
    if item.command in _FLOWN_TO:  # the next leg starts at this waypoint
        v.leg_start_m = _item_enu(v, item)[:2]
    elif item.command in NAV_COMMANDS:  # or where a takeoff, landing or return left it
        v.leg_start_m = (v.body.east_m, v.body.north_m)
    if item.seq + 1 < len(v.mission.items):
        v.mission_current = item.seq + 1
        if at_once:
            v.telemetry.emit_now(mavlink.MAVLINK_MSG_ID_MISSION_CURRENT)
    else:
        v.mission_current = item.seq + 1
        _mission_end(v)


def _execute_item(v: VehicleState, item: MissionItem) -> Setpoint | None:
    """Setpoint for ``item``; None once it is complete (and progress has advanced)."""
    cmd = item.command
    if not v.armed:
        return None
    if not v.mission_climb_done and cmd != mavlink.MAV_CMD_NAV_TAKEOFF:
        # PX4 takes off on its own in Mission mode: climb above the first item first.
        if cmd in NAV_COMMANDS - {mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH}:
            up = max(_item_enu(v, item)[2], v.limits.takeoff_alt_m)
        else:
            up = v.limits.takeoff_alt_m
        if v.body.up_m < up - ALT_ACCEPT_M:
            return Setpoint(
                east_m=v.body.east_m,
                north_m=v.body.north_m,
                up_m=up,
                speed_m_s=v.cruise_speed_m_s,
            )
        v.mission_climb_done = True
    if cmd == mavlink.MAV_CMD_DO_CHANGE_SPEED:
        if item.param2 > 0:
            v.speed_override_m_s = item.param2
        _item_done(v, item)
        return None
    if cmd == mavlink.MAV_CMD_NAV_TAKEOFF:
        up = _item_enu(v, item)[2]
        v.mission_climb_done = True
        if v.body.up_m >= up - ALT_ACCEPT_M:
            _item_done(v, item)
            return None
        return Setpoint(
            east_m=v.body.east_m,
            north_m=v.body.north_m,
            up_m=up,
            speed_m_s=v.cruise_speed_m_s,
        )
    if cmd == mavlink.MAV_CMD_NAV_LAND:
        over = None if (item.x, item.y) == (0, 0) else _item_enu(v, item)[:2]
        setpoint = land_setpoint(v, over)
        if setpoint is None and v.touchdown_at_s is not None:
            _item_done(v, item)
        return setpoint
    if cmd == mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH:
        setpoint = rtl_setpoint(v)
        if setpoint is None:
            _item_done(v, item)
        return setpoint
    if cmd in _FLOWN_TO:
        return _waypoint_setpoint(v, item)
    _item_done(v, item)  # accepted no-op commands (camera, gimbal, yaw)
    return None


def _waypoint_setpoint(v: VehicleState, item: MissionItem) -> Setpoint | None:
    east, north, up = _item_enu(v, item)
    speed = v.cruise_speed_m_s
    radius = (
        item.param2
        if (item.command == mavlink.MAV_CMD_NAV_WAYPOINT and item.param2 > 0)
        else v.limits.acceptance_radius_m
    )
    setpoint = Setpoint(
        east_m=east,
        north_m=north,
        up_m=up,
        speed_m_s=speed,
        exit_speed_m_s=_exit_speed_m_s(v, item, (east, north), radius),
        leg_start_m=_leg_start_m(v),
    )
    if v.hold_until_s is None:
        arrived = (
            v.body.horizontal_distance_m(east, north) <= radius
            and abs(v.body.up_m - up) <= ALT_ACCEPT_M
        )
        if not arrived:
            return setpoint
        if item.command == mavlink.MAV_CMD_NAV_LOITER_UNLIM:
            v.hold_until_s = math.inf
        else:
            v.hold_until_s = v.t_sim_s + max(item.param1, 0.0)
    if v.t_sim_s < v.hold_until_s:
        return Setpoint(east_m=east, north_m=north, up_m=up, speed_m_s=speed)
    _item_done(v, item)
    return None
