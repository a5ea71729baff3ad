"""MAVLink 2 message signing on the stub's link, as ArduPilot keeps it (GCS_Signing.cpp).

With a key (``--signing-key`` at boot, or a SETUP_SIGNING message later) the vehicle signs
everything it sends (pymavlink's signer, link id 0, timestamps from the wall clock, never
falling behind one it has accepted) and checks every frame it receives:

- a frame that carries a signature must verify with the key, and its timestamp must be newer
  than the last one accepted on its (link id, system id, component id) stream; a stream not
  seen before may start at most NEW_STREAM_WINDOW_S behind the vehicle's clock. Otherwise it is
  dropped (``bad_signature``, ``replay``, ``old_stream``).
- an unsigned frame is dropped (``unsigned``) when signed frames are required
  (``--require-signed``, ArduPilot's behaviour on every link but USB), except RADIO_STATUS and
  RADIO, which telemetry radios inject unsigned (ArduPilot's accept list). Without it unsigned
  frames are accepted, as ArduPilot does on its USB link.

Each drop is logged, and said in a STATUSTEXT to the ground station (at most one per
STATUS_INTERVAL_S of wall time per reason, with the count since the last). SETUP_SIGNING
installs a key and initial timestamp and activates it at once; an all-zero key with a zero
timestamp turns signing off (ArduPilot's rules). The key lives in memory only.

This module is independent of the companion's checker (companion.link.signing) on purpose: the
vehicle and the companion meet only over MAVLink.
"""

from __future__ import annotations

import hashlib
import hmac
import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import ardupilotmega as mavlink

logger = logging.getLogger(__name__)

KEY_BYTES = 32
SIGNATURE_BYTES = 13
EPOCH_2015_UNIX_S = 1_420_070_400
TICKS_PER_S = 100_000  # timestamp units (10 us) per second
NEW_STREAM_WINDOW_S = 60.0
STATUS_INTERVAL_S = 2.0
ACCEPT_UNSIGNED = frozenset({mavlink.MAVLINK_MSG_ID_RADIO_STATUS, mavlink.MAVLINK_MSG_ID_RADIO})
LINK_ID = 0


def timestamp_now() -> int:
    """Now as a signing timestamp: 10 us units since 2015-01-01 UTC."""
    return int((time.time() - EPOCH_2015_UNIX_S) * TICKS_PER_S)


def read_key(path: str) -> bytes:
    """The 32-byte key in ``path`` (ValueError if it is not 32 bytes)."""
    with open(path, "rb") as f:
        key = f.read()
    if len(key) != KEY_BYTES:
        raise ValueError(f"{path}: a signing key is {KEY_BYTES} bytes, got {len(key)}")
    return key


@dataclass
class SigningStats:
    """Frames accepted and dropped, by reason (mutable, owned by the link's signing)."""

    accepted_signed: int = 0
    accepted_unsigned: int = 0
    rejected: dict[str, int] = field(default_factory=dict)


class LinkSigning:
    """The signing state of one link: ``accept(msg)`` for every received message,
    ``before_send()`` before every packed one.

    Parameters
    ----------
    mav:
        The link's outgoing pymavlink encoder, whose signing this configures.
    key:
        The secret (32 bytes) or None (signing off until SETUP_SIGNING).
    require_signed:
        Drop unsigned frames while a key is active (but RADIO_STATUS and RADIO).
    status_text:
        Sends a STATUSTEXT (severity, text) to the ground station.
    """

    def __init__(self, *, mav: mavlink.MAVLink, key: bytes | None, require_signed: bool,
                 status_text: Callable[[int, str], None]) -> None:
        self._mav = mav
        self.require_signed = require_signed
        self.stats = SigningStats()
        self.streams: dict[tuple[int, int, int], int] = {}
        self._status_text = status_text
        self._last_text_s: dict[str, float] = {}
        self._untold: dict[str, int] = {}
        self.key: bytes | None = None
        if key is not None:
            self.install(key, timestamp_now())

    @property
    def active(self) -> bool:
        """A key is installed: outgoing frames are signed, incoming ones checked."""
        return self.key is not None

    def install(self, key: bytes, initial_timestamp: int) -> None:
        """Activate ``key`` from ``initial_timestamp`` (10 us units since 2015); an all-zero key
        with a zero timestamp turns signing off."""
        if initial_timestamp == 0 and not any(key):
            self.key = None
            self._mav.signing.secret_key = None
            self._mav.signing.sign_outgoing = False
            logger.warning("signing disabled by SETUP_SIGNING")
            return
        self.key = bytes(key)
        self.streams.clear()
        signing = self._mav.signing
        signing.secret_key = self.key
        signing.link_id = LINK_ID
        signing.sign_outgoing = True
        signing.timestamp = max(initial_timestamp, timestamp_now())
        logger.info("signing active (require signed: %s)", self.require_signed)

    def before_send(self) -> None:
        """Keep the outgoing timestamp on the wall clock (pymavlink adds one per frame)."""
        if self.key is not None:
            self._mav.signing.timestamp = max(self._mav.signing.timestamp, timestamp_now())

    def accept(self, msg: mavlink.MAVLink_message) -> bool:
        """Whether a received message may be acted on; a drop is counted, logged and told."""
        if self.key is None:
            return True
        frame = bytes(msg.get_msgbuf())
        signed = frame[0] == mavlink.PROTOCOL_MARKER_V2 and bool(
            frame[2] & mavlink.MAVLINK_IFLAG_SIGNED)
        if not signed:
            if not self.require_signed or msg.get_msgId() in ACCEPT_UNSIGNED:
                self.stats.accepted_unsigned += 1
                return True
            return self._reject("unsigned", msg)
        reason = self._check(frame)
        if reason is not None:
            return self._reject(reason, msg)
        self.stats.accepted_signed += 1
        return True

    def _check(self, frame: bytes) -> str | None:
        """None if the signature verifies and its timestamp is new on its stream, else why."""
        assert self.key is not None
        block = frame[-SIGNATURE_BYTES:]
        timestamp = int.from_bytes(block[1:7], "little")
        expected = hashlib.sha256(self.key + frame[:-6]).digest()[:6]
        if not hmac.compare_digest(expected, block[7:]):
            return "bad_signature"
        stream = (block[0], frame[5], frame[6])
        last = self.streams.get(stream)
        if last is not None and timestamp <= last:
            return "replay"
        own = self._mav.signing.timestamp
        if last is None and timestamp + NEW_STREAM_WINDOW_S * TICKS_PER_S < own:
            return "old_stream"
        self.streams[stream] = timestamp
        self._mav.signing.timestamp = max(own, timestamp)
        return None

    def _reject(self, reason: str, msg: mavlink.MAVLink_message) -> bool:
        stats = self.stats.rejected
        stats[reason] = stats.get(reason, 0) + 1
        source = f"{msg.get_srcSystem()}/{msg.get_srcComponent()}"
        logger.warning("signing: rejected %s %s from %s (%d %s so far)", reason, msg.get_type(),
                       source, stats[reason], reason)
        self._untold[reason] = self._untold.get(reason, 0) + 1
        now = time.monotonic()
        if now - self._last_text_s.get(reason, -STATUS_INTERVAL_S) >= STATUS_INTERVAL_S:
            count = self._untold.pop(reason)
            more = f" x{count}" if count > 1 else ""
            self._status_text(mavlink.MAV_SEVERITY_WARNING,
                              f"signing: {reason} {msg.get_type()} {source}{more}"[:50])
            self._last_text_s[reason] = now
        return False
