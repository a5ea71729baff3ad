"""The vehicle side of the MAVLink mission protocol (https://mavlink.io/en/services/mission.html).

Upload (MISSION_COUNT -> MISSION_REQUEST_INT/MISSION_REQUEST -> MISSION_ITEM_INT/MISSION_ITEM ->
MISSION_ACK) with item timeouts and re-requests on the wall clock, download (MISSION_REQUEST_LIST
-> MISSION_COUNT -> requests answered in the item type they ask for), clear, and set current.
Errors are answered with the spec's MISSION_ACK codes; during an upload, items from anyone but
its partner are ignored (the transfer is between two parties). Only plan type MISSION is
stored; a fence or rally upload is refused with MAV_MISSION_UNSUPPORTED and downloads as empty.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, replace

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from .mission_items import POSITION_COMMANDS, MissionItem, check_item

logger = logging.getLogger(__name__)



@dataclass(frozen=True)
class UploadTimeouts:
    """How an autopilot waits for upload items, in wall seconds.

    ``resend_s``: an awaited item is re-requested this long after the request (PX4 0.25,
    ArduPilot 1). ``give_up_s``: with nothing heard from the partner for this long the upload
    is abandoned; ArduPilot then sends MISSION_ACK MAV_MISSION_OPERATION_CANCELLED
    (``cancel_ack``), PX4 only a STATUSTEXT "Operation timeout" and the client times out.
    """

    resend_s: float
    give_up_s: float
    cancel_ack: bool


PX4_UPLOAD = UploadTimeouts(resend_s=0.25, give_up_s=5.0, cancel_ack=False)
ARDUPILOT_UPLOAD = UploadTimeouts(resend_s=1.0, give_up_s=8.0, cancel_ack=True)
# MAVSDK's uploader does not resend its last item when the final MISSION_ACK is lost (it only
# waits, then reports TIMEOUT), so the vehicle repeats that ACK this many times, spaced by
# FINAL_ACK_SPACING_S wall seconds, unless the client speaks again first.
FINAL_ACK_REPEATS = 2
FINAL_ACK_SPACING_S = 0.05
DEFAULT_MAX_ITEMS = 1000
_NOT_A_NUMBER = {"x": mavlink.MAV_MISSION_INVALID_PARAM5_X,
                 "y": mavlink.MAV_MISSION_INVALID_PARAM6_Y, "z": mavlink.MAV_MISSION_INVALID_PARAM7}

@dataclass
class _Upload:
    """An upload in progress (mutable, owned by the server)."""

    partner: tuple[int, int]
    count: int
    items: list[MissionItem]
    deadline_wall_s: float
    heard_wall_s: float  # the partner's last message of this upload


class MissionServer:
    """Stores the mission and serves the mission protocol for one vehicle.

    Parameters
    ----------
    mav:
        pymavlink encoder of the vehicle's link.
    send:
        Sends one encoded message.
    request_with_float:
        Request upload items with MISSION_REQUEST (ArduPilot) instead of MISSION_REQUEST_INT.
    timeouts:
        Item re-request and give-up times, and how the vehicle says it gave up.
    home_item:
        For ArduPilot: returns the home item that is mission item 0 (None for PX4).
    on_changed:
        Called after a completed upload or a clear, with the new items.
    on_set_current:
        Called with a requested current seq; returns False if the vehicle refuses it.
    max_items:
        Largest MISSION_COUNT accepted (more: MAV_MISSION_NO_SPACE).
    abandon_uploads:
        A fault: the first this many uploads are given up at their first item, as after a
        silent link (``timeouts`` says how).
    wall_s:
        Monotonic wall clock in seconds, for the item timeouts.
    """

    def __init__(
        self,
        *,
        mav: mavlink.MAVLink,
        send: Callable[[mavlink.MAVLink_message], None],
        request_with_float: bool,
        timeouts: UploadTimeouts,
        home_item: Callable[[], MissionItem] | None,
        on_changed: Callable[[tuple[MissionItem, ...]], None],
        on_set_current: Callable[[int], bool],
        max_items: int = DEFAULT_MAX_ITEMS,
        abandon_uploads: int = 0,
        wall_s: Callable[[], float] = time.monotonic,
    ) -> None:
        self._mav = mav
        self._send = send
        self._request_with_float = request_with_float
        self._timeouts = timeouts
        self._abandon_uploads = abandon_uploads
        self._home_item = home_item
        self._on_changed = on_changed
        self._on_set_current = on_set_current
        self._max_items = max_items
        self._wall_s = wall_s
        self._upload: _Upload | None = None
        self._last_upload_count: int | None = None
        self.items: tuple[MissionItem, ...] = ()
        self.mission_id = 0  # bumped on every change, sent as the opaque mission id
        self.retransmissions = 0  # item re-requests sent (for tests and logs)
        self._final_ack_to: tuple[int, int] | None = None
        self._final_acks_left = 0
        self._final_ack_due_wall_s = 0.0
        self._handlers: dict[int, Callable[[mavlink.MAVLink_message], None]] = {
            mavlink.MAVLINK_MSG_ID_MISSION_COUNT: self._on_count,
            mavlink.MAVLINK_MSG_ID_MISSION_ITEM_INT: self._on_item,
            mavlink.MAVLINK_MSG_ID_MISSION_ITEM: self._on_item,
            mavlink.MAVLINK_MSG_ID_MISSION_REQUEST_LIST: self._on_request_list,
            mavlink.MAVLINK_MSG_ID_MISSION_REQUEST_INT: self._on_request,
            mavlink.MAVLINK_MSG_ID_MISSION_REQUEST: self._on_request,
            mavlink.MAVLINK_MSG_ID_MISSION_ACK: self._on_ack,
            mavlink.MAVLINK_MSG_ID_MISSION_CLEAR_ALL: self._on_clear_all,
            mavlink.MAVLINK_MSG_ID_MISSION_SET_CURRENT: self._on_set_current_msg,
        }

    @property
    def message_ids(self) -> frozenset[int]:
        """MAVLink message ids this server handles."""
        return frozenset(self._handlers)

    def handle(self, msg: mavlink.MAVLink_message) -> None:
        """Process one mission-protocol message addressed to the vehicle."""
        self._final_acks_left = 0  # the client moved on: no more repeated final ACKs
        self._handlers[msg.get_msgId()](msg)

    def poll(self) -> None:
        """Re-request the awaited item after a timeout, give the upload up after a silence;
        repeat the final ACK of a completed upload."""
        now_s = self._wall_s()
        if self._final_acks_left and self._final_ack_to and now_s >= self._final_ack_due_wall_s:
            self._final_acks_left -= 1
            self._final_ack_due_wall_s = now_s + FINAL_ACK_SPACING_S
            self._ack(self._final_ack_to, mavlink.MAV_MISSION_ACCEPTED)
        upload = self._upload
        if upload is None:
            return
        if now_s - upload.heard_wall_s > self._timeouts.give_up_s:
            logger.warning("mission upload timed out at item %d", len(upload.items))
            self._give_up(upload)
        elif now_s >= upload.deadline_wall_s:
            self.retransmissions += 1
            self._request(upload)

    def _give_up(self, upload: _Upload) -> None:
        self._upload = None
        if self._timeouts.cancel_ack:
            self._ack(upload.partner, mavlink.MAV_MISSION_OPERATION_CANCELLED)
        else:
            self._send(self._mav.statustext_encode(mavlink.MAV_SEVERITY_CRITICAL,
                                                   b"Operation timeout", 0, 0))

    def stored_items(self) -> tuple[MissionItem, ...]:
        """Items as a client downloads them (ArduPilot: a fresh home at seq 0)."""
        if self._home_item is None:
            return self.items
        home = self._home_item()
        return (home, *self.items[1:])

    # -- upload -------------------------------------------------------------------------------

    def _on_count(self, msg: mavlink.MAVLink_message) -> None:
        partner = (msg.get_srcSystem(), msg.get_srcComponent())
        if msg.mission_type != mavlink.MAV_MISSION_TYPE_MISSION:
            self._ack(partner, mavlink.MAV_MISSION_UNSUPPORTED, msg.mission_type)
            return
        if msg.count > self._max_items:
            self._ack(partner, mavlink.MAV_MISSION_NO_SPACE)
            return
        if msg.count == 0:
            self._upload = None
            self._store(())
            self._ack(partner, mavlink.MAV_MISSION_ACCEPTED)
            return
        # A new MISSION_COUNT (also mid-transfer) starts the upload over.
        if self._upload is not None:
            logger.info("MISSION_COUNT restarts the upload at item %d", len(self._upload.items))
        self._upload = _Upload(partner=partner, count=msg.count, items=[], deadline_wall_s=0.0,
                               heard_wall_s=self._wall_s())
        self._request(self._upload)

    def _on_item(self, msg: mavlink.MAVLink_message) -> None:
        partner = (msg.get_srcSystem(), msg.get_srcComponent())
        upload = self._upload
        if upload is None:
            if self._last_upload_count is not None and msg.seq == self._last_upload_count - 1:
                # Our final ACK was lost and the client resent the last item: ACK again.
                logger.info("last mission item %d again: MISSION_ACK repeated", msg.seq)
                self._ack(partner, mavlink.MAV_MISSION_ACCEPTED)
            else:
                logger.info("mission item %d outside an upload ignored", msg.seq)
            return
        if partner != upload.partner:
            logger.info("mission item %d from %d/%d, not the upload's partner, ignored",
                        msg.seq, *partner)
            return
        upload.heard_wall_s = self._wall_s()
        if self._abandon_uploads:
            self._abandon_uploads -= 1
            logger.warning("mission upload abandoned at item %d (fault)", msg.seq)
            self._give_up(upload)
            return
        expected = len(upload.items)
        if msg.seq < expected:
            logger.debug("duplicate mission item %d ignored", msg.seq)
            return
        if msg.seq > expected:
            logger.warning("mission item %d out of sequence (expected %d)", msg.seq, expected)
            self._fail(mavlink.MAV_MISSION_INVALID_SEQUENCE)
            return
        unset = [name for name, value in (("x", msg.x), ("y", msg.y), ("z", msg.z))
                 if not math.isfinite(value)]
        if {"x", "y"} & set(unset) or (unset and msg.command in POSITION_COMMANDS):
            # a position must be one; x and y are stored as integers (degE7)
            logger.warning("mission item %d refused: %s not a number", msg.seq, ", ".join(unset))
            self._fail(_NOT_A_NUMBER[unset[0]])
            return
        item = MissionItem.from_message(msg)
        result = check_item(item)
        if result != mavlink.MAV_MISSION_ACCEPTED:
            logger.warning(
                "mission item %d refused (frame %d, command %d): result %d",
                item.seq,
                item.frame,
                item.command,
                result,
            )
            self._fail(result)
            return
        upload.items.append(replace(item, mission_type=mavlink.MAV_MISSION_TYPE_MISSION))
        if len(upload.items) < upload.count:
            self._request(upload)
            return
        self._upload = None
        self._last_upload_count = upload.count
        self._store(tuple(upload.items))
        self._ack(upload.partner, mavlink.MAV_MISSION_ACCEPTED)
        self._final_ack_to = upload.partner
        self._final_acks_left = FINAL_ACK_REPEATS
        self._final_ack_due_wall_s = self._wall_s() + FINAL_ACK_SPACING_S
        logger.info("mission of %d items uploaded", upload.count)

    def _request(self, upload: _Upload) -> None:
        seq = len(upload.items)
        if self._request_with_float:
            msg = self._mav.mission_request_encode(*upload.partner, seq, 0)
        else:
            msg = self._mav.mission_request_int_encode(*upload.partner, seq, 0)
        self._send(msg)
        upload.deadline_wall_s = self._wall_s() + self._timeouts.resend_s

    def _fail(self, result: int) -> None:
        assert self._upload is not None
        self._ack(self._upload.partner, result)
        self._upload = None

    def _store(self, items: tuple[MissionItem, ...]) -> None:
        if self._home_item is not None and items:
            items = (self._home_item(), *items[1:])
        self.items = tuple(replace(item, current=0) for item in items)
        self.mission_id = (self.mission_id + 1) & 0xFFFFFFFF
        self._on_changed(self.items)

    # -- download -----------------------------------------------------------------------------

    def _on_request_list(self, msg: mavlink.MAVLink_message) -> None:
        partner = (msg.get_srcSystem(), msg.get_srcComponent())
        if msg.mission_type != mavlink.MAV_MISSION_TYPE_MISSION:
            self._send(self._mav.mission_count_encode(*partner, 0, msg.mission_type))
            return
        count = len(self.stored_items())
        self._send(self._mav.mission_count_encode(*partner, count, msg.mission_type))

    def _on_request(self, msg: mavlink.MAVLink_message) -> None:
        partner = (msg.get_srcSystem(), msg.get_srcComponent())
        items = self.stored_items()
        if msg.mission_type != mavlink.MAV_MISSION_TYPE_MISSION or not 0 <= msg.seq < len(items):
            self._ack(partner, mavlink.MAV_MISSION_INVALID_SEQUENCE, msg.mission_type)
            return
        as_float = msg.get_msgId() == mavlink.MAVLINK_MSG_ID_MISSION_REQUEST
        self._send(items[msg.seq].to_message(self._mav, partner, as_float))

    def _on_ack(self, msg: mavlink.MAVLink_message) -> None:
        # The end of a download, or a client cancelling its upload.
        partner = (msg.get_srcSystem(), msg.get_srcComponent())
        if self._upload is not None and self._upload.partner == partner:
            logger.info("mission upload cancelled by the client (result %d)", msg.type)
            self._upload = None

    # -- clear and set current ----------------------------------------------------------------

    def _on_clear_all(self, msg: mavlink.MAVLink_message) -> None:
        partner = (msg.get_srcSystem(), msg.get_srcComponent())
        if msg.mission_type not in (mavlink.MAV_MISSION_TYPE_MISSION, mavlink.MAV_MISSION_TYPE_ALL):
            self._ack(partner, mavlink.MAV_MISSION_UNSUPPORTED, msg.mission_type)
            return
        self._upload = None
        self._last_upload_count = None
        self._store(())
        self._ack(partner, mavlink.MAV_MISSION_ACCEPTED, msg.mission_type)

    def _on_set_current_msg(self, msg: mavlink.MAVLink_message) -> None:
        if not self._on_set_current(msg.seq):
            logger.warning("MISSION_SET_CURRENT %d refused", msg.seq)

    def _ack(
        self,
        partner: tuple[int, int],
        result: int,
        mission_type: int = mavlink.MAV_MISSION_TYPE_MISSION,
    ) -> None:
        self._send(self._mav.mission_ack_encode(*partner, result, mission_type))
