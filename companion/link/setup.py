"""Install a signing key on a vehicle with SETUP_SIGNING (``companion signing setup``).

SETUP_SIGNING carries the key in the clear, so it must travel only over a link nobody else can
hear (a USB cable); the command refuses unless the user says so. The vehicle is found by its
HEARTBEAT (the first autopilot on the link), sent the key and the current timestamp (unsigned:
ArduPilot accepts unsigned frames on its USB port), and the key counts as installed once a
HEARTBEAT signed with it verifies. ArduPilot stores the key (and its timestamp) and signs from
then on; an all-zero key with a zero timestamp would turn signing off.
"""

from __future__ import annotations

import select
import time
from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from companion.errors import VehicleError
from companion.link.signing import SigningClock, Verifier
from companion.link.transport import LinkUrl, open_transport

HEARTBEAT_TIMEOUT_S = 10.0
CONFIRM_TIMEOUT_S = 5.0
SEND_INTERVAL_S = 1.0
GCS_SYSTEM_ID = 255
GCS_COMPONENT_ID = 190


@dataclass(frozen=True)
class Installed:
    """The vehicle that now signs with the key: its system and component id."""

    system_id: int
    component_id: int


def install_key(url: str, key: bytes, timeout_s: float = HEARTBEAT_TIMEOUT_S) -> Installed:
    """Send ``key`` to the first autopilot heard on ``url`` and wait until it signs with it
    (seconds: ``timeout_s`` for the first heartbeat, CONFIRM_TIMEOUT_S for a signed one).
    VehicleError if no autopilot answers or none signs with the key."""
    transport = open_transport(LinkUrl.parse(url))
    parser = mavlink.MAVLink(None)
    parser.robust_parsing = True
    out = mavlink.MAVLink(None, srcSystem=GCS_SYSTEM_ID, srcComponent=GCS_COMPONENT_ID)
    clock = SigningClock()
    verifier = Verifier(key, clock)
    target: Installed | None = None
    deadline = time.monotonic() + timeout_s
    sent_s = -SEND_INTERVAL_S
    try:
        while (remaining := deadline - time.monotonic()) > 0:
            if target is not None and time.monotonic() - sent_s >= SEND_INTERVAL_S:
                msg = out.setup_signing_encode(target.system_id, target.component_id, list(key),
                                               clock.next())
                transport.send(msg.pack(out))
                sent_s = time.monotonic()
            readable, _, _ = select.select([transport.fileno()], [], [],
                                           min(remaining, SEND_INTERVAL_S))
            if not readable:
                continue
            data, peer = transport.receive()
            for msg in parser.parse_buffer(data) or []:
                if not isinstance(msg, mavlink.MAVLink_heartbeat_message) or (
                        msg.autopilot == mavlink.MAV_AUTOPILOT_INVALID):
                    continue
                transport.accepted(peer)
                if target is None:
                    target = Installed(msg.get_srcSystem(), msg.get_srcComponent())
                    deadline = time.monotonic() + CONFIRM_TIMEOUT_S
                elif (msg.get_srcSystem() == target.system_id
                      and verifier.check(bytes(msg.get_msgbuf())) == "ok"):
                    return target
    finally:
        transport.close()
    if target is None:
        raise VehicleError(f"no autopilot heartbeat on {url} within {timeout_s:g} s "
                           "(check the URL and that the vehicle is powered)")
    raise VehicleError(f"system {target.system_id} did not sign with the key within "
                       f"{CONFIRM_TIMEOUT_S:g} s of SETUP_SIGNING (does its firmware support "
                       "signing? PX4 needs MAV_SIGN_CFG set)")
