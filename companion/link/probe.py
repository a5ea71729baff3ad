"""A short look at the vehicle link before an unsigned flight: does the vehicle sign it?

Without a key ``fly`` hands the link to MAVSDK, whose frames are unsigned. A vehicle holding a
signing key ignores them (ArduPilot on every port but USB, ``sitl-stub --require-signed``),
yet MAVSDK, holding none, reads the vehicle's signed frames like any other: it finds the
autopilot, then every stream request and command times out and the flight hangs. So ``fly``
first listens on the vehicle's URL for the first autopilot HEARTBEAT (at most LOOK_TIMEOUT_S)
and, when that one is signed (MAVLink 2 incompatibility flag 0x01), stops with one line
naming ``--signing-key``, before MAVSDK opens the link.

The look opens the link as the signing relay does (companion.link.transport) and closes it
again: ``udpin`` binds the port and hears what the vehicle sends there, ``tcpout`` connects,
``serial`` opens the port; it sends a ground station HEARTBEAT each second, as MAVSDK does, for
a vehicle that answers only whoever speaks (``udpout``). No verdict, and MAVSDK connects as
before and says what is wrong, when the link cannot be opened here (a port in use, a refused
connection), its form is one the transports do not take (``tcpin``, ``serialflow``), or no
autopilot is heard in time (a vehicle not up yet, or one that answers no unsigned frame).
"""

from __future__ import annotations

import select
import time
from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from companion.errors import CompanionError, NeedsOptionError
from companion.link.relay import parse_datagram
from companion.link.signing import is_signed
from companion.link.transport import LinkUrl, open_transport

LOOK_TIMEOUT_S = 3.0
"""How long to listen for the first autopilot HEARTBEAT (sent at 1 Hz)."""
HEARTBEAT_INTERVAL_S = 1.0
GCS_SYSTEM_ID, GCS_COMPONENT_ID = 245, 190
"""MAVSDK's own ids as a ground station, so the vehicle sees one ground station."""


@dataclass(frozen=True)
class Heard:
    """The first autopilot HEARTBEAT on a link: its sender and whether it was signed."""

    system_id: int
    component_id: int
    signed: bool


def first_heartbeat(url: str, timeout_s: float = LOOK_TIMEOUT_S) -> Heard | None:
    """The first autopilot HEARTBEAT heard on ``url`` within ``timeout_s`` seconds; None when
    the link cannot be opened here or none came (see the module)."""
    try:
        transport = open_transport(LinkUrl.parse(url), tcp_connect_timeout_s=timeout_s)
    except (CompanionError, OSError):
        return None
    stream = mavlink.MAVLink(None)
    stream.robust_parsing = True
    gcs = mavlink.MAVLink(None, srcSystem=GCS_SYSTEM_ID, srcComponent=GCS_COMPONENT_ID)
    heartbeat = gcs.heartbeat_encode(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0,
                                     mavlink.MAV_STATE_ACTIVE)
    deadline = time.monotonic() + timeout_s
    sent_s = -HEARTBEAT_INTERVAL_S
    try:
        while (remaining := deadline - time.monotonic()) > 0:
            if time.monotonic() - sent_s >= HEARTBEAT_INTERVAL_S:
                transport.send(heartbeat.pack(gcs))
                sent_s = time.monotonic()
            readable, _, _ = select.select([transport.fileno()], [], [],
                                           min(remaining, HEARTBEAT_INTERVAL_S))
            if not readable:
                continue
            data, peer = transport.receive()
            if not data:
                return None  # the TCP peer closed
            msgs = (parse_datagram(data) if peer is not None  # a datagram: parsed on its own
                    else stream.parse_buffer(data) or [])
            for msg in msgs:
                if (isinstance(msg, mavlink.MAVLink_heartbeat_message)
                        and msg.autopilot != mavlink.MAV_AUTOPILOT_INVALID):
                    return Heard(msg.get_srcSystem(), msg.get_srcComponent(),
                                 is_signed(bytes(msg.get_msgbuf())))
    except OSError:
        return None
    finally:
        transport.close()
    return None


def refuse_signed_link(url: str, timeout_s: float = LOOK_TIMEOUT_S) -> None:
    """NeedsOptionError when the first autopilot heard on ``url`` (within ``timeout_s``
    seconds) signs its frames: unsigned, the flight would hang on commands it ignores."""
    heard = first_heartbeat(url, timeout_s)
    if heard is not None and heard.signed:
        raise NeedsOptionError(
            f"the vehicle on {url} signs its link (system {heard.system_id}'s heartbeat is "
            "MAVLink 2 signed) and ignores unsigned commands: fly it with --signing-key "
            "KEYFILE, the key installed on it (docs/security.md)")
