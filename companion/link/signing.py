"""MAVLink 2 message signing: the signing clock, signing a frame and checking one (the key
files: :mod:`~companion.link.key_file`).

The signature (mavlink.io, "Message Signing") is 13 bytes appended to a MAVLink 2 frame whose
incompatibility flags carry 0x01: the link id (1 byte), a 48-bit timestamp in 10 microsecond
units since 2015-01-01 00:00 UTC (little endian), and the first 6 bytes of
``SHA-256(secret_key + header + payload + crc + link_id + timestamp)``. Setting the flag changes
the header, so the CRC is computed again (with the message's CRC_EXTRA) before signing.

A receiver keeps the last timestamp of every stream, a stream being the (link id, system id,
component id) triple, and accepts a signed frame only if its timestamp is newer than that
stream's last; a stream not seen before is accepted if its timestamp is at most
NEW_STREAM_WINDOW_S behind the receiver's own clock. A stream's timestamp moves only once the
signature has been checked (pymavlink moves it before checking, so one forged frame with a far
future timestamp would lock the stream out; that is why the check is written here).
"""

from __future__ import annotations

import hashlib
import hmac
import struct
import time
from dataclasses import dataclass
from typing import Literal

from pymavlink.dialects.v20 import ardupilotmega as mavlink

SIGNATURE_BYTES = 13
IFLAG_SIGNED = 0x01
MAVLINK2_STX = 0xFD
MAVLINK1_STX = 0xFE
HEADER2_BYTES = 10
EPOCH_2015_UNIX_S = 1_420_070_400
TICKS_PER_S = 100_000
"""Timestamp units per second (10 microseconds each)."""
NEW_STREAM_WINDOW_S = 60.0
MAX_TIMESTAMP = (1 << 48) - 1

Verdict = Literal["ok", "unsigned", "bad_signature", "replay", "old_stream"]
"""What a check found: accepted, or why not (``old_stream``: a new stream whose first
timestamp is more than NEW_STREAM_WINDOW_S behind the receiver's clock)."""


def timestamp_now(unix_s: float | None = None) -> int:
    """The signing timestamp of ``unix_s`` (default: now): 10 us units since 2015-01-01 UTC."""
    t = time.time() if unix_s is None else unix_s
    return max(0, int((t - EPOCH_2015_UNIX_S) * TICKS_PER_S))


class SigningClock:
    """The sender's timestamps: the wall clock, but always at least one tick after the last one
    given or seen, so they increase strictly on the link (the spec's rule)."""

    def __init__(self, unix_s: float | None = None) -> None:
        self.last = timestamp_now(unix_s)

    def next(self) -> int:
        """A timestamp strictly greater than every one before."""
        self.last = max(timestamp_now(), self.last + 1)
        return self.last

    def seen(self, timestamp: int) -> None:
        """An accepted incoming timestamp: ours never falls behind it (the spec's rule)."""
        self.last = max(self.last, timestamp)


def _crc(data: bytes, crc_extra: int) -> int:
    crc = mavlink.x25crc(data)
    crc.accumulate(bytes([crc_extra]))
    return int(crc.crc)


def _mavlink2_unsigned(frame: bytes) -> bytes | None:
    """The MAVLink 2 form of a frame without signature or CRC (header + payload), or None when
    it cannot be signed (a message unknown to the dialect: its CRC_EXTRA is needed)."""
    if frame[0] == MAVLINK1_STX:
        length, seq, sysid, compid, msgid = frame[1], frame[2], frame[3], frame[4], frame[5]
        payload = frame[6:6 + length]
        compat = 0
    else:
        length, compat, seq, sysid, compid = frame[1], frame[3], frame[4], frame[5], frame[6]
        msgid = frame[7] | frame[8] << 8 | frame[9] << 16
        payload = frame[HEADER2_BYTES:HEADER2_BYTES + length]
    if msgid not in mavlink.mavlink_map:
        return None
    header = struct.pack("<BBBBBBB", MAVLINK2_STX, length, IFLAG_SIGNED, compat, seq, sysid,
                         compid) + struct.pack("<I", msgid)[:3]
    return header + payload


def sign_frame(frame: bytes, key: bytes, link_id: int, timestamp: int) -> bytes | None:
    """``frame`` (one MAVLink 1 or 2 frame, unsigned or signed) as a signed MAVLink 2 frame:
    the signed flag set, the CRC recomputed, a signature of ``link_id`` (0-255) and
    ``timestamp`` (10 us units since 2015) appended. None for a message the dialect does not
    know (its CRC cannot be recomputed)."""
    body = _mavlink2_unsigned(frame)
    if body is None:
        return None
    msgid = body[7] | body[8] << 8 | body[9] << 16
    signed = body + struct.pack("<H", _crc(body[1:], mavlink.mavlink_map[msgid].crc_extra))
    signed += struct.pack("<B", link_id) + struct.pack("<Q", timestamp)[:6]
    return signed + hashlib.sha256(key + signed).digest()[:6]


def is_signed(frame: bytes) -> bool:
    """The frame is MAVLink 2 with the signed flag and room for a signature."""
    return (frame[0] == MAVLINK2_STX and bool(frame[2] & IFLAG_SIGNED)
            and len(frame) >= HEADER2_BYTES + 2 + SIGNATURE_BYTES)


@dataclass(frozen=True)
class Signature:
    """A frame's signature block: link id, timestamp (10 us units since 2015), stream."""

    link_id: int
    timestamp: int
    system_id: int
    component_id: int

    @property
    def stream(self) -> tuple[int, int, int]:
        """The (link id, system id, component id) stream the timestamp rule applies to."""
        return (self.link_id, self.system_id, self.component_id)


def signature_of(frame: bytes) -> Signature:
    """The signature block of a signed frame (see :func:`is_signed`)."""
    block = frame[-SIGNATURE_BYTES:]
    return Signature(link_id=block[0], timestamp=int.from_bytes(block[1:7], "little"),
                     system_id=frame[5], component_id=frame[6])


class Verifier:
    """Checks incoming frames against one key and remembers each stream's last timestamp.

    ``clock`` is the receiver's own signing clock (new streams are judged against it, and it
    follows every accepted timestamp)."""

    def __init__(self, key: bytes, clock: SigningClock) -> None:
        self.key = key
        self.clock = clock
        self.streams: dict[tuple[int, int, int], int] = {}

    def check(self, frame: bytes) -> Verdict:
        """Whether ``frame`` (one whole frame, its CRC already checked) is signed with the key
        and newer than its stream's last; an accepted frame moves its stream on."""
        if not is_signed(frame):
            return "unsigned"
        sig = signature_of(frame)
        expected = hashlib.sha256(self.key + frame[:-6]).digest()[:6]
        if not hmac.compare_digest(expected, frame[-6:]):
            return "bad_signature"
        last = self.streams.get(sig.stream)
        if last is not None and sig.timestamp <= last:
            return "replay"
        if last is None and sig.timestamp + NEW_STREAM_WINDOW_S * TICKS_PER_S < self.clock.last:
            return "old_stream"
        self.streams[sig.stream] = sig.timestamp
        self.clock.seen(sig.timestamp)
        return "ok"
