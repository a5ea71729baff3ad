"""Cursor-on-Target: the vehicle and the emitter estimate on the team's TAK map (ATAK, WinTAK).

Fed, as the web view is, by following the field log (companion.view.follower), never by the
flight loop: each ``vehicle`` record sends the vehicle as a friendly air track at its position,
with its heading and ground speed as the track's course and speed (in a log without vehicle
records, one from before them, each ``measurement`` does, its course and speed from the
measurement before); each primary ``estimate`` with a position sends the emitter as a marker
whose circular error ``ce`` is the estimate's 95 % radius (``radius95_m``: the result's radius,
the posterior of every reading or ML-CH's own covariance; never the CRLB, a floor). Every event
carries a stale time, after which TAK greys it out.

What the follower delivers at once (the whole of a finished log, or a flight's lines since the
last poll) is sent as its newest vehicle and newest emitter only: TAK keeps one marker per uid,
so the history in between would be a burst of thousands of events that only move the markers
to where they end. The vehicle is stamped with its record's own UTC time (a finished flight's
vehicle shows as stale at once: it is no longer there); the emitter with the time it is sent
(the answer stands now).

The XML is written with the standard library: two event types with a handful of attributes
need no framework (pytak brings its own queue workers and configuration), and the sender must
never make the flight wait: UDP datagrams are sent without blocking (a full socket buffer drops
the event), a TCP stream drops events while its buffer is past ``TCP_BUFFER_BYTES`` or while it
is reconnecting.

Heights: CoT's ``hae`` is above the WGS84 ellipsoid; we send the logged height above mean sea
level (home's altitude plus the height above home), within the geoid's tens of metres, and
``le`` (vertical error) as unknown.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import socket
import time
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from datetime import UTC, datetime, timedelta
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

from companion.errors import ConfigError
from companion.view.follower import Line, LogFollower

log = logging.getLogger(__name__)

VEHICLE_TYPE = "a-f-A-M-H-Q"
"""Friendly, air, military, rotary wing, drone (MIL-STD-2525 via the CoT type tree): the PX4 and
ArduCopter multicopters the companion flies (a fixed wing would be ``a-f-A-M-F-Q``)."""
VEHICLE_HOW = "m-g"
"""The vehicle's position: machine, GPS-derived."""
ESTIMATE_HOW = "m-f"
"""The emitter's position: machine, fused (computed from many RSSI readings, not measured)."""
ESTIMATE_TYPE = "a-u-G"
"""Unknown, ground: the emitter as found, not yet identified."""
VEHICLE_STALE_S = 30.0
"""Seconds after its event that TAK shows the vehicle as stale (no news from us)."""
ESTIMATE_STALE_S = 600.0
"""Seconds an estimate stays fresh on the map."""
UNKNOWN_ERROR_M = 9999999.0
"""CoT's value for an error not known (``ce`` without a radius, ``le`` always)."""
TCP_BUFFER_BYTES = 256 * 1024
"""Bytes a TCP stream may have queued before further events are dropped."""
CONNECT_TIMEOUT_S = 2.0
RECONNECT_S = 5.0
"""Seconds between two attempts to reach a TCP receiver."""


@dataclass(frozen=True)
class CotTarget:
    """Where events go: ``udp`` (unicast or multicast) or ``tcp``, host and port."""

    scheme: str
    host: str
    port: int

    @property
    def multicast(self) -> bool:
        """The host is an IPv4 multicast group (224.0.0.0/4)."""
        try:
            return 224 <= int(self.host.split(".")[0]) <= 239 and self.host.count(".") == 3
        except ValueError:
            return False


def parse_cot_url(text: str) -> CotTarget:
    """``udp://239.2.3.1:6969`` (TAK's SA multicast), ``udp://HOST:PORT`` or
    ``tcp://HOST:PORT``; one ConfigError naming ``--cot`` otherwise."""
    parts = urlsplit(text)
    try:
        port = parts.port
    except ValueError:
        port = None
    if parts.scheme not in ("udp", "tcp") or not parts.hostname or port is None:
        raise ConfigError("--cot", f"expected udp://HOST:PORT or tcp://HOST:PORT (TAK's "
                                   f"multicast: udp://239.2.3.1:6969), got {text!r}")
    return CotTarget(parts.scheme, parts.hostname, port)


def _iso(t: datetime) -> str:
    return t.astimezone(UTC).strftime("%Y-%m-%dT%H:%M:%S.%f")[:-3] + "Z"


def cot_event(*, uid: str, cot_type: str, how: str, lat_deg: float, lon_deg: float, hae_m: float,
              ce_m: float | None, stale_s: float, callsign: str, remarks: str = "",
              course_deg: float | None = None, speed_m_s: float | None = None,
              now: datetime | None = None) -> bytes:
    """One CoT 2.0 event (UTF-8 XML): a point (WGS84 degrees, ``hae_m`` metres, ``ce_m`` the
    95 % circular error in metres or None for unknown), valid for ``stale_s`` seconds from
    ``now``; optional track ``course_deg`` (clockwise from true north) and ``speed_m_s``."""
    t = now or datetime.now(UTC)
    event = ET.Element("event", version="2.0", uid=uid, type=cot_type, how=how,
                       time=_iso(t), start=_iso(t), stale=_iso(t + timedelta(seconds=stale_s)))
    ET.SubElement(event, "point", lat=f"{lat_deg:.7f}", lon=f"{lon_deg:.7f}",
                  hae=f"{hae_m:.1f}",
                  ce=f"{UNKNOWN_ERROR_M if ce_m is None else ce_m:.1f}",
                  le=f"{UNKNOWN_ERROR_M:.1f}")
    detail = ET.SubElement(event, "detail")
    ET.SubElement(detail, "contact", callsign=callsign)
    if course_deg is not None and speed_m_s is not None:
        ET.SubElement(detail, "track", course=f"{course_deg:.1f}", speed=f"{speed_m_s:.2f}")
    if remarks:
        ET.SubElement(detail, "remarks").text = remarks
    return ET.tostring(event, encoding="utf-8", xml_declaration=True)


class CotFeed:
    """Turns followed field-log lines into CoT events (pure: no I/O). ``uid`` prefixes both
    events' uids (``UID-vehicle``, ``UID-emitter``)."""

    def __init__(self, uid: str) -> None:
        self.uid = uid
        self._home_alt_m = 0.0
        self._origin_alt_m = 0.0
        self._last: dict[str, Any] | None = None
        self._vehicle_records = False

    def latest(self, lines: list[Line]) -> list[bytes]:
        """The events of a batch of lines: the newest vehicle and the newest emitter among
        them (module docstring), the vehicle first."""
        newest: dict[str, bytes] = {}
        for line in lines:
            newest.update(self._events(line))
        return [newest[marker] for marker in ("vehicle", "emitter") if marker in newest]

    def _events(self, line: Line) -> list[tuple[str, bytes]]:
        """The events of one line with their marker: the vehicle for a vehicle record (for a
        measurement in a log without them), the emitter for a primary estimate with a
        position; none for the rest."""
        d = line.data
        if line.kind == "header":
            self._home_alt_m = float((d.get("home") or {}).get("alt_m") or 0.0)
            self._origin_alt_m = float((d.get("origin") or {}).get("alt_m") or 0.0)
            return []
        if line.kind == "vehicle":
            self._vehicle_records = True
            return [("vehicle", self._vehicle(d, d.get("heading_deg"), d.get("ground_speed_m_s"),
                                              _status_remarks(d)))]
        if line.kind == "measurement" and not self._vehicle_records:
            course, speed = self._course_from_last(d)
            return [("vehicle", self._vehicle(d, course, speed,
                                              f"RSSI {d['rssi_dbm']:.1f} dBm"))]
        if line.kind == "estimate" and d.get("primary") and d.get("lat_deg") is not None:
            return [("emitter", self._emitter(d))]
        return []

    def _course_from_last(self, m: dict[str, Any]) -> tuple[float | None, float | None]:
        """Course (degrees from north) and speed (m/s) from the measurement before."""
        last, self._last = self._last, m
        if last is not None:
            de, dn = m["east_m"] - last["east_m"], m["north_m"] - last["north_m"]
            dt = m["t_mono_s"] - last["t_mono_s"]
            if math.hypot(de, dn) > 0 and dt > 0:
                return math.degrees(math.atan2(de, dn)) % 360.0, math.hypot(de, dn) / dt
        return None, None

    def _vehicle(self, m: dict[str, Any], course: float | None, speed: float | None,
                 remarks: str) -> bytes:
        return cot_event(uid=f"{self.uid}-vehicle", cot_type=VEHICLE_TYPE, how=VEHICLE_HOW,
                         lat_deg=m["lat_deg"], lon_deg=m["lon_deg"],
                         hae_m=self._home_alt_m + m["alt_rel_m"], ce_m=None,
                         stale_s=VEHICLE_STALE_S, callsign=f"{self.uid} UAV",
                         remarks=remarks, course_deg=course, speed_m_s=speed,
                         now=_record_time(m))

    def _emitter(self, e: dict[str, Any]) -> bytes:
        radius = e.get("radius95_m")
        return cot_event(uid=f"{self.uid}-emitter", cot_type=ESTIMATE_TYPE, how=ESTIMATE_HOW,
                         lat_deg=e["lat_deg"], lon_deg=e["lon_deg"],
                         hae_m=self._origin_alt_m + (e.get("up_m") or 0.0), ce_m=radius,
                         stale_s=ESTIMATE_STALE_S, callsign=f"{self.uid} emitter",
                         remarks=(f"{e['strategy']}/{e['reference']} estimate after "
                                  f"{e['measurement_index'] + 1} measurements; ce = 95 % "
                                  "radius" + ("" if radius is not None else " (not known)")))


def _record_time(record: dict[str, Any]) -> datetime | None:
    """A record's own UTC time (``t_utc``), or None (then: now) where it has none readable."""
    try:
        t = datetime.fromisoformat(str(record["t_utc"]).replace("Z", "+00:00"))
    except (KeyError, ValueError):
        return None
    return t if t.tzinfo is not None else t.replace(tzinfo=UTC)


def _status_remarks(v: dict[str, Any]) -> str:
    """The vehicle record's battery, link and flight mode, as TAK's remarks."""
    parts = [f"battery {v['battery_pct']:.0f} %" if v.get("battery_pct") is not None else "",
             f"link {v.get('link', 'ok')}", v.get("flight_mode") or ""]
    return ", ".join(p for p in parts if p)


class CotSender:
    """Sends events to one target without ever waiting on it (module docstring)."""

    def __init__(self, target: CotTarget, multicast_ttl: int = 1) -> None:
        self.target = target
        self.sent = self.dropped = 0
        self._udp: socket.socket | None = None
        self._writer: asyncio.StreamWriter | None = None
        self._next_connect_s = 0.0
        if target.scheme == "udp":
            self._udp = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            self._udp.setblocking(False)
            if target.multicast:
                self._udp.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL, multicast_ttl)

    async def send(self, event: bytes) -> None:
        """Send one event, or drop it (counted) when the target cannot take it now."""
        if self._udp is not None:
            try:
                self._udp.sendto(event, (self.target.host, self.target.port))
                self.sent += 1
            except OSError as e:  # buffer full, no route: the flight goes on
                self.dropped += 1
                log.debug("cot: dropped an event (%s)", e)
            return
        writer = await self._connected()
        if writer is None or writer.transport.get_write_buffer_size() > TCP_BUFFER_BYTES:
            self.dropped += 1
            return
        writer.write(event)
        self.sent += 1

    async def _connected(self) -> asyncio.StreamWriter | None:
        if self._writer is not None and self._writer.is_closing():
            self._writer = None
        if self._writer is None and time.monotonic() >= self._next_connect_s:
            self._next_connect_s = time.monotonic() + RECONNECT_S
            try:
                async with asyncio.timeout(CONNECT_TIMEOUT_S):
                    _, self._writer = await asyncio.open_connection(self.target.host,
                                                                    self.target.port)
            except (OSError, TimeoutError) as e:
                log.warning("cot: cannot reach tcp://%s:%d (%s); retrying every %g s",
                            self.target.host, self.target.port, e, RECONNECT_S)
        return self._writer

    async def close(self) -> None:
        """Close the socket or stream."""
        if self._udp is not None:
            self._udp.close()
        if self._writer is not None:
            self._writer.close()
            with contextlib.suppress(OSError):
                await self._writer.wait_closed()


async def run_cot(log_path: str | Path, target: CotTarget, uid: str) -> None:
    """Follow ``log_path`` and send its CoT events to ``target`` until cancelled."""
    feed, sender = CotFeed(uid), CotSender(target)
    try:
        async for batch in LogFollower(log_path).follow():
            for event in feed.latest(batch):
                await sender.send(event)
    finally:
        await sender.close()
        log.info("cot: %d events sent, %d dropped", sender.sent, sender.dropped)
