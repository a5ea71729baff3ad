"""Hostile and broken MAVLink datagrams for the fuzz flights (tests/sitl/test_fuzz_link.py).

Every generator draws from one seeded ``random.Random``, so a failing run is reproduced by its
seed. The categories: random bytes, truncated valid frames, valid frames with a flipped CRC
byte, MAVLink 1 and 2 frames of message ids the dialect does not have, valid frames whose
fields are out of range (``refused_commands``, each with the reason a correct autopilot
refuses or ignores it), and floods.
"""

from __future__ import annotations

import math
import random
import struct
from collections.abc import Callable, Iterator

from pymavlink.dialects.v20 import ardupilotmega as mavlink

NAN, INF = math.nan, math.inf
HOSTILE_SYSTEM, HOSTILE_COMPONENT = 200, 190
"""The source of the hostile ground-station frames: not MAVSDK (245/190), so never the
partner of MAVSDK's mission upload."""
VEHICLE = (1, 1)
KNOWN_COMMANDS = frozenset(mavlink.enums["MAV_CMD"])
UNKNOWN_V1_IDS = tuple(i for i in range(256) if i not in mavlink.mavlink_map)
INT32_MAX = 2**31 - 1
SIGNATURE_BYTES = 13


def encoder(system: int, component: int, key: bytes | None = None) -> mavlink.MAVLink:
    """A pymavlink encoder for frames from ``system``/``component`` (signed with ``key``)."""
    mav = mavlink.MAVLink(None, srcSystem=system, srcComponent=component)
    if key is not None:
        mav.signing.secret_key = key
        mav.signing.sign_outgoing = True
        mav.signing.timestamp = 1
    return mav


def pack(mav: mavlink.MAVLink, msg: mavlink.MAVLink_message) -> bytes:
    """One frame of ``msg`` (the encoder's sequence number moves on)."""
    frame = bytes(msg.pack(mav))
    mav.seq = (mav.seq + 1) % 256
    return frame


def random_bytes(rng: random.Random) -> bytes:
    """1 to 300 random bytes, half of them starting with a MAVLink 1 or 2 start byte."""
    data = bytearray(rng.randbytes(rng.randint(1, 300)))
    if rng.random() < 0.5:
        data[0] = rng.choice((mavlink.PROTOCOL_MARKER_V1, mavlink.PROTOCOL_MARKER_V2))
    return bytes(data)


def truncated(rng: random.Random, frame: bytes) -> bytes:
    """``frame`` cut short (at least its start byte kept, at least one byte lost)."""
    return frame[: rng.randint(1, len(frame) - 1)]


def bad_crc(rng: random.Random, frame: bytes) -> bytes:
    """``frame`` with one bit of one of its two CRC bytes flipped (before the signature of a
    signed frame)."""
    data = bytearray(frame)
    signed = data[0] == mavlink.PROTOCOL_MARKER_V2 and data[2] & mavlink.MAVLINK_IFLAG_SIGNED
    end = len(data) - (SIGNATURE_BYTES if signed else 0)
    data[end - 1 - rng.randint(0, 1)] ^= 1 << rng.randint(0, 7)
    return bytes(data)


def unknown_v1(rng: random.Random, src: tuple[int, int]) -> bytes:
    """A MAVLink 1 frame of a message id the dialect lacks (random payload and CRC)."""
    payload = rng.randbytes(rng.randint(0, 255))
    header = bytes([mavlink.PROTOCOL_MARKER_V1, len(payload), rng.randint(0, 255), *src,
                    rng.choice(UNKNOWN_V1_IDS)])
    return header + payload + rng.randbytes(2)


def unknown_v2(rng: random.Random, src: tuple[int, int]) -> bytes:
    """A MAVLink 2 frame of a random 24-bit message id the dialect lacks."""
    while (msg_id := rng.randint(256, 2**24 - 1)) in mavlink.mavlink_map:
        pass
    payload = rng.randbytes(rng.randint(1, 255))
    header = bytes([mavlink.PROTOCOL_MARKER_V2, len(payload), 0, 0, rng.randint(0, 255), *src])
    return header + struct.pack("<I", msg_id)[:3] + payload + rng.randbytes(2)


def unknown_command_id(rng: random.Random) -> int:
    """A MAV_CMD id that no dialect defines."""
    while (command := rng.randint(1, 65_535)) in KNOWN_COMMANDS:
        pass
    return command


def _long(mav: mavlink.MAVLink, command: int, *params: float,
          target: int = 1) -> mavlink.MAVLink_message:
    p = [*params, 0, 0, 0, 0, 0, 0, 0][:7]
    return mav.command_long_encode(target, 1, command, 0, *p)


def refused_commands(mav: mavlink.MAVLink, rng: random.Random) -> list[mavlink.MAVLink_message]:
    """Valid frames with out-of-range fields that a correct autopilot refuses or ignores in a
    mission flight, so none may change it (why, beside each). None starts a mission upload,
    arms, disarms or switches to a real mode: those are valid commands a real PX4 obeys from
    any sender on an unsigned link."""
    pick = rng.choice
    c = mavlink
    return [
        # no such command: COMMAND_ACK UNSUPPORTED
        _long(mav, unknown_command_id(rng), *(rng.uniform(-1e9, 1e9) for _ in range(7))),
        mav.command_int_encode(1, 1, 200, unknown_command_id(rng), 0, 0, NAN, INF, -INF, NAN,
                               INT32_MAX, -INT32_MAX, NAN),
        # no such message to send or stream (NaN, inf, or an id beyond the 24 bits)
        _long(mav, c.MAV_CMD_REQUEST_MESSAGE, pick((NAN, INF, -INF, 1e12, -1.0))),
        _long(mav, c.MAV_CMD_SET_MESSAGE_INTERVAL, pick((NAN, INF, 1e12)), 100_000.0),
        _long(mav, c.MAV_CMD_GET_MESSAGE_INTERVAL, pick((NAN, -INF, 1e12))),
        # a stream interval that is not a number: no interval at all
        _long(mav, c.MAV_CMD_SET_MESSAGE_INTERVAL, c.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, NAN),
        # no such flight mode (PX4 main mode 99, NaN, inf, negative; custom mode all ones)
        _long(mav, c.MAV_CMD_DO_SET_MODE, c.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
              pick((99.0, NAN, INF, -3.0, 1e9)), pick((0.0, NAN, 77.0))),
        mav.set_mode_encode(1, c.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, pick((0xFFFFFFFF, 0x63000000))),
        # no such mission item to continue from
        _long(mav, c.MAV_CMD_DO_SET_MISSION_CURRENT, pick((NAN, INF, 65_535.0, -5.0))),
        mav.mission_set_current_encode(1, 1, pick((65_535, 60_000))),
        # a home that is no position (PX4 denies non-finite coordinates)
        _long(mav, c.MAV_CMD_DO_SET_HOME, 0, 0, 0, 0, pick((NAN, INF)), NAN, pick((NAN, -INF))),
        # a speed that is not a number: no change (only a speed above 0 is applied)
        _long(mav, c.MAV_CMD_DO_CHANGE_SPEED, 1, NAN, -1, 0),
        # the dangerous commands, addressed to another vehicle (system 77): not ours
        _long(mav, c.MAV_CMD_NAV_RETURN_TO_LAUNCH, target=77),
        _long(mav, c.MAV_CMD_COMPONENT_ARM_DISARM, 0, 21196, target=77),
        # a mission larger than any storage (NO_SPACE; the stored one is kept), and of a
        # plan type that does not exist (UNSUPPORTED)
        mav.mission_count_encode(1, 1, 65_535, 0),
        mav.mission_count_encode(1, 1, 3, 99),
        # mission items and an ACK from a system that is not the upload's partner (ignored)
        mav.mission_item_int_encode(1, 1, rng.randint(0, 65_535), 6, c.MAV_CMD_NAV_WAYPOINT, 0, 1,
                                    NAN, INF, 0, NAN, 2_000_000_000, -2_000_000_000, NAN),
        mav.mission_item_encode(1, 1, rng.randint(0, 40), 3, c.MAV_CMD_NAV_WAYPOINT, 0, 1, 0, 0,
                                0, 0, NAN, INF, NAN),
        mav.mission_ack_encode(1, 1, c.MAV_MISSION_ERROR, 0),
        # a download request for an item that does not exist (INVALID_SEQUENCE)
        mav.mission_request_int_encode(1, 1, 65_535, 0),
        # an unknown parameter (ignored), an index past the last (no answer)
        mav.param_set_encode(1, 1, b"NO_SUCH_PARAM", NAN, c.MAV_PARAM_TYPE_REAL32),
        mav.param_request_read_encode(1, 1, b"", 32_767),
        # a setpoint outside OFFBOARD/GUIDED (ignored in a mission), with absurd fields
        mav.set_position_target_global_int_encode(0, 1, 1, 6, 0, INT32_MAX, -INT32_MAX, NAN,
                                                  INF, NAN, 0, 0, 0, 0, NAN, INF),
        # a heartbeat of nonsense types from another system, and a TIMESYNC answer nobody asked
        mav.heartbeat_encode(255, 255, 255, 0xFFFFFFFF, 255, 255),
        mav.timesync_encode(rng.randint(1, 2**62), rng.randint(-(2**62), 2**62)),
    ]


def dangerous(mav: mavlink.MAVLink) -> list[mavlink.MAVLink_message]:
    """Commands that would end the survey if obeyed: sent only with a broken CRC or cut short,
    so a parser that acted on a damaged frame fails the flight."""
    c = mavlink
    return [
        _long(mav, c.MAV_CMD_NAV_RETURN_TO_LAUNCH),
        _long(mav, c.MAV_CMD_COMPONENT_ARM_DISARM, 0, 21196),
        _long(mav, c.MAV_CMD_DO_SET_MODE, c.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4, 3),
        mav.mission_clear_all_encode(1, 1, 0),
    ]


Generator = Callable[[random.Random], bytes]


def toward_vehicle(mav: mavlink.MAVLink) -> dict[str, Generator]:
    """The categories injected toward a vehicle as if from its ground station."""
    src = (mav.srcSystem, mav.srcComponent)
    return {
        "random_bytes": random_bytes,
        "truncated": lambda rng: truncated(rng, pack(mav, rng.choice(dangerous(mav)))),
        "bad_crc": lambda rng: bad_crc(rng, pack(mav, rng.choice(dangerous(mav)))),
        "unknown_v1": lambda rng: unknown_v1(rng, src),
        "unknown_v2": lambda rng: unknown_v2(rng, src),
        "out_of_range": lambda rng: pack(mav, rng.choice(refused_commands(mav, rng))),
    }


def mixed(rng: random.Random, generators: dict[str, Generator]) -> Iterator[tuple[str, bytes]]:
    """An endless stream of (category, datagram), categories drawn uniformly."""
    names = sorted(generators)
    while True:
        name = rng.choice(names)
        yield name, generators[name](rng)
