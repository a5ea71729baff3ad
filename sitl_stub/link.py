"""The MAVLink 2 link over UDP, with fault injection (loss, latency, jitter, outage, duplicates)
and MAVLink 2 signing (sitl_stub.signing).

pymavlink is used only to encode and decode; this module owns the socket so that faults can be
applied per datagram in both directions. Each datagram is parsed alone, and damaged frames and
frames of unknown message ids are dropped before signing or the vehicle sees them. In ``udpin``
mode the link replies to the last sender of a frame it accepted, so a sender whose frames
signing drops cannot take the link over.
"""

from __future__ import annotations

import asyncio
import logging
import random
from collections.abc import Callable
from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from .signing import LinkSigning

logger = logging.getLogger(__name__)


@dataclass(frozen=True, kw_only=True)
class LinkFaults:
    """Faults applied to every datagram, independently in each direction.

    ``loss_pct`` and ``duplicate_pct`` are percentages (0 to 100); ``latency_ms`` is the one-way
    wall-clock delay and ``jitter_ms`` the half-width of a uniform spread around it (so packets
    can be reordered); the outage window drops everything from ``outage_start_s`` for
    ``outage_duration_s``, both in simulated seconds since boot.
    """

    loss_pct: float = 0.0
    latency_ms: float = 0.0
    jitter_ms: float = 0.0
    duplicate_pct: float = 0.0
    outage_start_s: float | None = None
    outage_duration_s: float = 0.0

    def __post_init__(self) -> None:
        for name in ("loss_pct", "duplicate_pct"):
            value = getattr(self, name)
            if not 0.0 <= value <= 100.0:
                raise ValueError(f"{name} must be in [0, 100], got {value}")
        if self.latency_ms < 0 or self.jitter_ms < 0 or self.outage_duration_s < 0:
            raise ValueError("latency_ms, jitter_ms and outage_duration_s must be >= 0")

    def in_outage(self, t_sim_s: float) -> bool:
        """True while the link is down at simulated time ``t_sim_s``."""
        if self.outage_start_s is None:
            return False
        return self.outage_start_s <= t_sim_s < self.outage_start_s + self.outage_duration_s


@dataclass(frozen=True, kw_only=True)
class Endpoint:
    """A UDP endpoint: ``udpout`` sends to host:port, ``udpin`` listens on it and replies to
    the last sender (pymavlink's convention)."""

    mode: str
    host: str
    port: int

    @classmethod
    def parse(cls, url: str) -> Endpoint:
        """Parse ``udpout:HOST:PORT`` or ``udpin:HOST:PORT`` (``udp:`` means ``udpin``)."""
        try:
            mode, host, port_text = url.split(":")
            port = int(port_text)
        except ValueError as e:
            raise ValueError(f"endpoint must look like udpout:127.0.0.1:14540, got {url!r}") from e
        mode = {"udp": "udpin"}.get(mode, mode)
        if mode not in ("udpin", "udpout"):
            raise ValueError(f"endpoint mode must be udpin or udpout, got {url!r}")
        return cls(mode=mode, host=host, port=port)

    def __str__(self) -> str:
        return f"{self.mode}:{self.host}:{self.port}"


@dataclass
class LinkStats:
    """Datagram counters (mutable, owned by the link)."""

    tx_sent: int = 0
    tx_dropped: int = 0
    tx_duplicated: int = 0
    rx_received: int = 0
    rx_dropped: int = 0


def parse_datagram(data: bytes) -> list[mavlink.MAVLink_message]:
    """The frames of one UDP datagram, parsed on their own: a datagram carries whole frames, so
    a truncated one is dropped with its datagram instead of swallowing the start of the next
    (one parser across datagrams would). Damaged frames come back as MAVLink_bad_data and
    frames of ids the dialect lacks as MAVLink_unknown."""
    parser = mavlink.MAVLink(None)
    parser.robust_parsing = True
    return parser.parse_buffer(data) or []


class _Protocol(asyncio.DatagramProtocol):
    def __init__(self, link: MavlinkLink) -> None:
        self._link = link

    def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
        self._link._on_datagram(data, addr)

    def error_received(self, exc: Exception) -> None:
        # An ICMP port-unreachable while the client is not yet listening: expected, keep going.
        logger.debug("udp error on %s: %s", self._link.endpoint, exc)


class MavlinkLink:
    """One vehicle's MAVLink link: encode/decode with pymavlink, faults, one UDP socket.

    Parameters
    ----------
    endpoint:
        Where to send (``udpout``) or listen (``udpin``).
    system_id, component_id:
        Source ids stamped on every message sent.
    on_message:
        Called with each decoded message that survived the receive-side faults.
    t_sim_s:
        Simulated clock, for the outage window.
    faults:
        Initial faults; replace at run time by assigning ``link.faults``.
    seed:
        Seed of the fault random generator (the faults are reproducible).
    signing_key, require_signed:
        The MAVLink 2 signing key (32 bytes; None: unsigned until a SETUP_SIGNING) and whether
        unsigned frames are dropped while a key is active (sitl_stub.signing).
    """

    def __init__(
        self,
        *,
        endpoint: Endpoint,
        system_id: int,
        component_id: int,
        on_message: Callable[[mavlink.MAVLink_message], None],
        t_sim_s: Callable[[], float],
        faults: LinkFaults | None = None,
        seed: int = 0,
        signing_key: bytes | None = None,
        require_signed: bool = False,
    ) -> None:
        self.endpoint = endpoint
        self.faults = faults or LinkFaults()
        self.stats = LinkStats()
        self.mav = mavlink.MAVLink(self, srcSystem=system_id, srcComponent=component_id)
        self.mav.robust_parsing = True
        self.signing = LinkSigning(mav=self.mav, key=signing_key, require_signed=require_signed,
                                   status_text=self._status_text)
        self._system_id = system_id
        self._on_message = on_message
        self._t_sim_s = t_sim_s
        self._rng = random.Random(seed)
        self._transport: asyncio.DatagramTransport | None = None
        self._remote: tuple[str, int] | None = None
        self._loop: asyncio.AbstractEventLoop | None = None

    async def open(self) -> None:
        """Open the UDP socket."""
        self._loop = asyncio.get_running_loop()
        if self.endpoint.mode == "udpout":
            self._remote = (self.endpoint.host, self.endpoint.port)
            transport, _ = await self._loop.create_datagram_endpoint(
                lambda: _Protocol(self), local_addr=("0.0.0.0", 0)
            )
        else:
            transport, _ = await self._loop.create_datagram_endpoint(
                lambda: _Protocol(self), local_addr=(self.endpoint.host, self.endpoint.port)
            )
        self._transport = transport
        logger.info("link open %s", self.endpoint)

    def close(self) -> None:
        """Close the socket; pending delayed datagrams are dropped."""
        if self._transport is not None:
            self._transport.close()
            self._transport = None

    def send(self, msg: mavlink.MAVLink_message) -> None:
        """Encode (signed while signing is active) and send one message (through the
        transmit-side faults)."""
        self.signing.before_send()
        self.mav.send(msg)

    def _status_text(self, severity: int, text: str) -> None:
        self.send(self.mav.statustext_encode(severity, text.encode(), 0, 0))

    # pymavlink calls write() from MAVLink.send() with the packed bytes.
    def write(self, buf: bytes) -> None:
        """Transmit one packed MAVLink frame (pymavlink's file interface)."""
        if self._transport is None or self._remote is None:
            return
        if self._dropped():
            self.stats.tx_dropped += 1
            return
        copies = 1
        if self.faults.duplicate_pct and self._rng.random() * 100.0 < self.faults.duplicate_pct:
            copies = 2
            self.stats.tx_duplicated += 1
        for _ in range(copies):
            self._after_delay(self._sendto, bytes(buf))
        self.stats.tx_sent += 1

    def _sendto(self, buf: bytes) -> None:
        if self._transport is not None and self._remote is not None:
            self._transport.sendto(buf, self._remote)

    def _dropped(self) -> bool:
        if self.faults.in_outage(self._t_sim_s()):
            return True
        return bool(self.faults.loss_pct) and self._rng.random() * 100.0 < self.faults.loss_pct

    def _after_delay(self, fn: Callable[[bytes], None], data: bytes) -> None:
        delay_ms = self.faults.latency_ms
        if self.faults.jitter_ms:
            delay_ms += self._rng.uniform(-self.faults.jitter_ms, self.faults.jitter_ms)
        if delay_ms <= 0.0 or self._loop is None:
            fn(data)
        else:
            self._loop.call_later(delay_ms / 1000.0, fn, data)

    def _on_datagram(self, data: bytes, addr: tuple[str, int]) -> None:
        self.stats.rx_received += 1
        if self._dropped():
            self.stats.rx_dropped += 1
            return
        self._after_delay(lambda d: self._decode(d, addr), data)

    def _decode(self, data: bytes, addr: tuple[str, int]) -> None:
        for msg in parse_datagram(data):
            if isinstance(msg, mavlink.MAVLink_bad_data | mavlink.MAVLink_unknown):
                logger.debug("bad data or unknown message on %s", self.endpoint)
                continue
            if not self.signing.accept(msg):
                continue
            if self.endpoint.mode == "udpin":
                self._remote = addr
            if isinstance(msg, mavlink.MAVLink_setup_signing_message):
                self._setup_signing(msg)
                continue
            self._on_message(msg)

    def _setup_signing(self, msg: mavlink.MAVLink_setup_signing_message) -> None:
        """SETUP_SIGNING: install its key at once (ArduPilot does not check the target)."""
        if msg.target_system not in (0, self._system_id):
            return
        self.signing.install(bytes(msg.secret_key), msg.initial_timestamp)
