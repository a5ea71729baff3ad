"""The MAVSDK connection URLs the companion accepts, checked before MAVSDK sees them."""

from __future__ import annotations

import re

from companion.errors import ConfigError

URL_FORMS = ("udpin://HOST:PORT (e.g. udpin://0.0.0.0:14540: PX4 SITL and most GCS outputs)",
             "udpout://HOST:PORT", "tcpin://HOST:PORT",
             "tcpout://HOST:PORT (e.g. tcpout://127.0.0.1:5760: ArduPilot SITL)",
             "serial:///dev/ttyUSB0:57600 (or serialflow:// with hardware flow control)")
_NETWORK = re.compile(r"^(udpin|udpout|tcpin|tcpout)://[A-Za-z0-9.\-]+:(\d{1,5})$")
_SERIAL = re.compile(r"^(serial|serialflow)://[^:]+:(\d+)$")


def check_connection_url(url: str, flag: str = "--connect") -> str:
    """``url`` if MAVSDK can open a connection of that form, else one ConfigError line naming
    the accepted forms."""
    network, serial = _NETWORK.match(url), _SERIAL.match(url)
    if network and 0 < int(network.group(2)) < 65536:
        return url
    if serial and int(serial.group(2)) > 0:
        return url
    raise ConfigError(flag, f"{url!r} is not a connection URL; use one of: "
                            f"{'; '.join(URL_FORMS)}")
