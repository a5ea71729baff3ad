"""MAVSDK's own log: routed to Python logging, and its dropped-callback warnings counted.

MAVSDK has one log callback per process (``mavsdk.log_subscribe``); the vehicle adapter
installs :func:`route` there. MAVSDK hands telemetry to Python from one thread through a bounded
queue; when that queue overflows it drops updates and warns "Dropping subscription callbacks
(N so far): a subscriber is not keeping up", N counting every drop since it started. That is
telemetry the flight never saw (a gap in the position track), so every such warning reaches the
listeners with its N. No mavsdk import here: levels are MAVSDK's ints (0 debug to 3 error).
"""

from __future__ import annotations

import logging
import re
import time
from collections import deque
from collections.abc import Callable

DROPPED_CALLBACKS = re.compile(r"Dropping subscription callbacks \((\d+) so far\)")
_LEVELS = {0: logging.DEBUG, 1: logging.DEBUG, 2: logging.WARNING, 3: logging.ERROR}
_log = logging.getLogger("mavsdk")
_listeners: set[Callable[[int], None]] = set()
_repeats: dict[str, int] = {}
"""MAVSDK's error lines seen so far by text: each is logged once, then counted (a refused
connection repeats its line every second)."""
_vehicle_texts: deque[tuple[float, str]] = deque(maxlen=32)
"""The vehicle's latest status texts (STATUSTEXT, as MAVSDK logs them) with the monotonic time
(seconds) they came: a refusal's reason is the vehicle's own words (:func:`vehicle_texts`)."""
_connecting = [False]
"""While a connection is being made its errors are only counted: the one-line VehicleError
that follows, or nothing if it connects, says them (:func:`connecting`)."""


def route(level: int, message: str, file: str | None, line: int) -> bool:
    """MAVSDK's log callback: vehicle status texts at INFO, MAVSDK's own lines at their level
    (its INFO as DEBUG); a dropped-callback warning also goes to every listener. Runs on a
    MAVSDK thread. Returns True: handled, MAVSDK prints nothing itself."""
    if "MAVLink:" in message:
        text = message.split("MAVLink:", 1)[1].strip()
        _vehicle_texts.append((time.monotonic(), text))
        _log.info("vehicle %s", text)
        return True
    if int(level) >= 3:
        _repeats[message] = _repeats.get(message, 0) + 1
        if _repeats[message] > 1 or _connecting[0]:
            return True
    _log.log(_LEVELS.get(int(level), logging.DEBUG), "%s (%s:%d)", message, file, line)
    dropped = DROPPED_CALLBACKS.search(message)
    if dropped is not None:
        for listener in tuple(_listeners):
            listener(int(dropped.group(1)))
    return True


def connecting(active: bool) -> None:
    """While ``active``, MAVSDK's error lines are counted, not logged (:func:`repeated_errors`
    gives them)."""
    _connecting[0] = active


def repeated_errors() -> str:
    """MAVSDK's error lines since the last call, with their counts (``Connect error:
    Connection refused, 29 times``), and forget them; "" when there were none."""
    said = "; ".join(f"{m}, {n} times" if n > 1 else m for m, n in _repeats.items())
    _repeats.clear()
    return said


def vehicle_texts(since_s: float) -> list[str]:
    """The vehicle's status texts received at or after ``since_s`` (monotonic seconds), oldest
    first (at most the last 32)."""
    return [text for t, text in tuple(_vehicle_texts) if t >= since_s]


def listen(listener: Callable[[int], None]) -> Callable[[], None]:
    """Call ``listener`` (on MAVSDK's thread) with N at each dropped-callback warning; returns
    the function that stops it. MAVSDK counts for the whole process, not per vehicle."""
    _listeners.add(listener)
    return lambda: _listeners.discard(listener)
