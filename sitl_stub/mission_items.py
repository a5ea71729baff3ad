"""Mission items as the vehicle stores them: the frames and commands it accepts, one item's
fields (MISSION_ITEM_INT and MISSION_ITEM alike) and the check of one item on upload."""

from __future__ import annotations

from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as mavlink

GLOBAL_FRAMES = frozenset(
    {
        mavlink.MAV_FRAME_GLOBAL,
        mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT,
        mavlink.MAV_FRAME_GLOBAL_INT,
        mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
    }
)
AMSL_FRAMES = frozenset({mavlink.MAV_FRAME_GLOBAL, mavlink.MAV_FRAME_GLOBAL_INT})
# Commands that fly to a position: they need a global frame.
POSITION_COMMANDS = frozenset(
    {
        mavlink.MAV_CMD_NAV_WAYPOINT,
        mavlink.MAV_CMD_NAV_LOITER_UNLIM,
        mavlink.MAV_CMD_NAV_LOITER_TIME,
        mavlink.MAV_CMD_NAV_LAND,
        mavlink.MAV_CMD_NAV_TAKEOFF,
    }
)
# Commands accepted and executed; the camera/gimbal/yaw ones MAVSDK may add are accepted as
# no-ops so that any MissionPlan uploads.
OTHER_COMMANDS = frozenset(
    {
        mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH,
        mavlink.MAV_CMD_DO_CHANGE_SPEED,
        mavlink.MAV_CMD_CONDITION_YAW,
        mavlink.MAV_CMD_DO_MOUNT_CONTROL,
        mavlink.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW,
        mavlink.MAV_CMD_IMAGE_START_CAPTURE,
        mavlink.MAV_CMD_IMAGE_STOP_CAPTURE,
        mavlink.MAV_CMD_VIDEO_START_CAPTURE,
        mavlink.MAV_CMD_VIDEO_STOP_CAPTURE,
        mavlink.MAV_CMD_DO_SET_CAM_TRIGG_DIST,
        mavlink.MAV_CMD_SET_CAMERA_MODE,
        mavlink.MAV_CMD_SET_CAMERA_ZOOM,
        mavlink.MAV_CMD_SET_CAMERA_FOCUS,
    }
)
NAV_COMMANDS = POSITION_COMMANDS | {mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH}


@dataclass(frozen=True, kw_only=True)
class MissionItem:
    """One stored mission item, as in MISSION_ITEM_INT: ``x``/``y`` are latitude/longitude in
    degrees * 1e7 for global frames (else param5/param6 as integers), ``z`` is altitude in metres
    (AMSL or relative to home, per ``frame``) or param7."""

    seq: int
    frame: int
    command: int
    current: int
    autocontinue: int
    param1: float
    param2: float
    param3: float
    param4: float
    x: int
    y: int
    z: float
    mission_type: int = mavlink.MAV_MISSION_TYPE_MISSION

    @property
    def lat_deg(self) -> float:
        """Latitude in degrees (global frames)."""
        return self.x / 1e7

    @property
    def lon_deg(self) -> float:
        """Longitude in degrees (global frames)."""
        return self.y / 1e7

    @property
    def alt_is_amsl(self) -> bool:
        """True if ``z`` is AMSL, False if relative to home."""
        return self.frame in AMSL_FRAMES

    @classmethod
    def from_message(cls, msg: mavlink.MAVLink_message) -> MissionItem:
        """From MISSION_ITEM_INT, or MISSION_ITEM (float degrees, converted to degE7)."""
        if msg.get_msgId() == mavlink.MAVLINK_MSG_ID_MISSION_ITEM and msg.frame in GLOBAL_FRAMES:
            x, y = round(msg.x * 1e7), round(msg.y * 1e7)
        else:
            x, y = round(msg.x), round(msg.y)
        return cls(
            seq=msg.seq,
            frame=msg.frame,
            command=msg.command,
            current=msg.current,
            autocontinue=msg.autocontinue,
            param1=msg.param1,
            param2=msg.param2,
            param3=msg.param3,
            param4=msg.param4,
            x=x,
            y=y,
            z=msg.z,
            mission_type=msg.mission_type,
        )

    def to_message(
        self, mav: mavlink.MAVLink, target: tuple[int, int], as_float: bool
    ) -> mavlink.MAVLink_message:
        """As MISSION_ITEM (``as_float``) or MISSION_ITEM_INT addressed to ``target``."""
        common = (self.frame, self.command, self.current, self.autocontinue)
        params = (self.param1, self.param2, self.param3, self.param4)
        if as_float:
            scale = 1e-7 if self.frame in GLOBAL_FRAMES else 1.0
            return mav.mission_item_encode(
                *target,
                self.seq,
                *common,
                *params,
                self.x * scale,
                self.y * scale,
                self.z,
                self.mission_type,
            )
        return mav.mission_item_int_encode(
            *target, self.seq, *common, *params, self.x, self.y, self.z, self.mission_type
        )


def check_item(item: MissionItem) -> int:
    """MAV_MISSION_RESULT for one item: ACCEPTED, or why the vehicle cannot store it."""
    if item.command in POSITION_COMMANDS:
        if item.frame not in GLOBAL_FRAMES:
            return mavlink.MAV_MISSION_UNSUPPORTED_FRAME
        takeoff_or_land_here = item.command in (
            mavlink.MAV_CMD_NAV_TAKEOFF,
            mavlink.MAV_CMD_NAV_LAND,
        ) and (item.x, item.y) == (0, 0)
        if not takeoff_or_land_here:
            if not -90e7 <= item.x <= 90e7:
                return mavlink.MAV_MISSION_INVALID_PARAM5_X
            if not -180e7 <= item.y <= 180e7:
                return mavlink.MAV_MISSION_INVALID_PARAM6_Y
        return mavlink.MAV_MISSION_ACCEPTED
    if item.command in OTHER_COMMANDS:
        if item.frame not in GLOBAL_FRAMES | {mavlink.MAV_FRAME_MISSION}:
            return mavlink.MAV_MISSION_UNSUPPORTED_FRAME
        return mavlink.MAV_MISSION_ACCEPTED
    return mavlink.MAV_MISSION_UNSUPPORTED
