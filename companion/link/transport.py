"""The signing relay's vehicle side: one MAVLink byte channel from a MAVSDK-style URL.

``udpin://HOST:PORT`` listens and answers the peer of the last frame the relay accepted (so a
sender whose frames are rejected cannot take the link over), ``udpout://HOST:PORT`` sends to
HOST:PORT, ``tcpout://HOST:PORT`` connects to a TCP server (ArduPilot SITL's SERIAL0), and
``serial:///dev/ttyUSB0:57600`` opens a serial port raw at that baud rate (POSIX termios).
The older spellings ``udp://`` (udpin) and ``tcp://`` (tcpout) are accepted too. Every
transport is a blocking file descriptor the relay waits on with ``select``.
"""

from __future__ import annotations

import contextlib
import os
import socket
import termios
import tty
from dataclasses import dataclass
from typing import Protocol

from companion.errors import ConfigError

MAX_DATAGRAM = 65_535
TCP_CONNECT_TIMEOUT_S = 10.0
BAUD_RATES = {rate: getattr(termios, f"B{rate}") for rate in (
    9600, 19200, 38400, 57600, 115200, 230400, 460800, 500000, 921600, 1000000, 1500000,
    2000000) if hasattr(termios, f"B{rate}")}
Peer = tuple[str, int] | None


class Transport(Protocol):
    """A MAVLink byte channel: ``receive`` after ``select`` says it is readable."""

    def fileno(self) -> int: ...

    def receive(self) -> tuple[bytes, Peer]:
        """Bytes that arrived (empty: the other end closed) and who sent them (UDP)."""
        ...

    def accepted(self, peer: Peer) -> None:
        """A frame from ``peer`` passed the checks: answer there from now on (udpin)."""
        ...

    def send(self, data: bytes) -> None:
        """Send bytes (dropped while there is no one to send to)."""
        ...

    def close(self) -> None: ...


@dataclass(frozen=True)
class LinkUrl:
    """A parsed vehicle URL: ``scheme`` udpin, udpout, tcpout or serial."""

    scheme: str
    host: str
    port: int

    @classmethod
    def parse(cls, url: str, field: str = "--connect") -> LinkUrl:
        """``udpin://0.0.0.0:14540``, ``udpout://..``, ``tcpout://..``, ``serial:///dev/X:BAUD``
        (a ConfigError naming ``field`` otherwise)."""
        scheme, sep, rest = url.partition("://")
        scheme = {"udp": "udpin", "tcp": "tcpout"}.get(scheme, scheme)
        host, _, port_text = rest.rpartition(":")
        if not sep or scheme not in ("udpin", "udpout", "tcpout", "serial") or not host:
            raise ConfigError(field, f"the signing relay takes udpin://HOST:PORT, "
                                     f"udpout://HOST:PORT, tcpout://HOST:PORT or "
                                     f"serial:///dev/DEVICE:BAUD, got {url!r}")
        try:
            port = int(port_text)
        except ValueError:
            raise ConfigError(field, f"the port or baud rate must be a number, got {url!r}"
                              ) from None
        if scheme == "serial" and port not in BAUD_RATES:
            raise ConfigError(field, f"baud rate must be one of {sorted(BAUD_RATES)}, got {port}")
        return cls(scheme=scheme, host=host, port=port)


class UdpTransport:
    """UDP: ``udpin`` binds host:port and answers the last accepted peer; ``udpout`` binds an
    ephemeral port and sends to host:port."""

    def __init__(self, url: LinkUrl) -> None:
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        if url.scheme == "udpin":
            self._sock.bind((url.host, url.port))
            self._peer: Peer = None
        else:
            self._sock.bind(("0.0.0.0", 0))
            self._peer = (url.host, url.port)
        self._listening = url.scheme == "udpin"

    @property
    def local_port(self) -> int:
        """The UDP port this end is bound to."""
        return int(self._sock.getsockname()[1])

    def fileno(self) -> int:
        return self._sock.fileno()

    def receive(self) -> tuple[bytes, Peer]:
        data, peer = self._sock.recvfrom(MAX_DATAGRAM)
        return data, peer

    def accepted(self, peer: Peer) -> None:
        if self._listening:
            self._peer = peer

    def send(self, data: bytes) -> None:
        if self._peer is None:
            return
        # nobody listening yet (ICMP port unreachable): lost, as a radio would lose it
        with contextlib.suppress(OSError):
            self._sock.sendto(data, self._peer)

    def close(self) -> None:
        self._sock.close()


class TcpTransport:
    """A TCP client (``tcpout``), connected within ``connect_timeout_s`` seconds."""

    def __init__(self, url: LinkUrl, connect_timeout_s: float = TCP_CONNECT_TIMEOUT_S) -> None:
        try:
            self._sock = socket.create_connection((url.host, url.port),
                                                  timeout=connect_timeout_s)
        except OSError as e:
            raise ConfigError("--connect", f"cannot connect to tcpout://{url.host}:{url.port} "
                                           f"({e.strerror or e})") from None
        self._sock.settimeout(None)
        self._sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)

    def fileno(self) -> int:
        return self._sock.fileno()

    def receive(self) -> tuple[bytes, Peer]:
        return self._sock.recv(MAX_DATAGRAM), None

    def accepted(self, peer: Peer) -> None:
        return None

    def send(self, data: bytes) -> None:
        self._sock.sendall(data)

    def close(self) -> None:
        self._sock.close()


class SerialTransport:
    """A serial port in raw mode (8N1, no flow control) at the URL's baud rate."""

    def __init__(self, url: LinkUrl) -> None:
        try:
            self._fd = os.open(url.host, os.O_RDWR | os.O_NOCTTY)
        except OSError as e:
            raise ConfigError("--connect", f"cannot open {url.host} ({e.strerror})") from None
        if os.isatty(self._fd):
            tty.setraw(self._fd)
            attrs = termios.tcgetattr(self._fd)
            attrs[4] = attrs[5] = BAUD_RATES[url.port]  # input and output speed
            attrs[2] &= ~termios.CRTSCTS
            termios.tcsetattr(self._fd, termios.TCSANOW, attrs)

    def fileno(self) -> int:
        return self._fd

    def receive(self) -> tuple[bytes, Peer]:
        return os.read(self._fd, 4096), None

    def accepted(self, peer: Peer) -> None:
        return None

    def send(self, data: bytes) -> None:
        view = memoryview(data)
        while view:
            view = view[os.write(self._fd, view):]

    def close(self) -> None:
        os.close(self._fd)


def open_transport(url: LinkUrl, tcp_connect_timeout_s: float = TCP_CONNECT_TIMEOUT_S
                   ) -> UdpTransport | TcpTransport | SerialTransport:
    """The transport of a parsed URL, open (a TCP one within ``tcp_connect_timeout_s``)."""
    if url.scheme in ("udpin", "udpout"):
        return UdpTransport(url)
    if url.scheme == "tcpout":
        return TcpTransport(url, tcp_connect_timeout_s)
    return SerialTransport(url)
