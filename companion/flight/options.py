"""How to fly: the options of one flight (vehicle URL, field log, primary strategy, control
mode, timeouts, time scale), as ``companion fly`` and the tests give them."""

from __future__ import annotations

from collections.abc import Callable, Coroutine
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

from companion.flight.vehicle import CONNECT_TIMEOUT_S
from companion.localization import Reference

if TYPE_CHECKING:
    from companion.flight.summary import FlightSummary

Control = Literal["mission", "guided", "observe"]


@dataclass(frozen=True, kw_only=True)
class FlightOptions:
    """How to fly: vehicle URL, field log path, primary strategy, control mode and the timeout
    of the whole survey (seconds).

    ``control``: ``mission`` uploads the survey, arms, takes off and starts it; ``guided`` flies
    the same waypoints as successive goto commands (for testbeds allowing only GUIDED and LAND);
    ``observe`` never commands the vehicle: the pilot flies and the companion measures whenever
    the vehicle comes within the acceptance radius of a waypoint not yet measured.

    ``time_scale``: vehicle seconds per companion second (``--sitl-stub --speedup``; 1 for a
    real vehicle); continuous sampling reads that much faster, for the field's readings per
    metre (docs/sampling.md, "Pacing").

    ``take_over``: fly a vehicle that is already armed (in the air, or in a mission another
    flight uploaded); without it such a vehicle is refused before anything is sent (observe
    control never commands, so it watches any vehicle).
    """

    url: str
    log_path: Path
    strategy: str
    reference: Reference
    control: Control = "mission"
    mission_timeout_s: float = 1800.0
    connect_timeout_s: float = CONNECT_TIMEOUT_S
    time_scale: float = 1.0
    take_over: bool = False
    link_events: Callable[[Callable[..., None]], Coroutine[Any, Any, None]] | None = None
    """A task that logs the link's own events through the callback until cancelled (the
    signing relay's ``link_rejected``, companion.link.process); None on a direct link."""
    vehicle_url: str | None = None
    """The vehicle's own URL when ``url`` is the signing relay's loopback port: what the
    console and the ``connected`` event name (None: ``url``)."""
    on_summary: Callable[[FlightSummary], None] | None = None
    """Given the flight's FlightSummary once the field log is open; it fills in as the flight
    goes, so the caller has what an interrupted flight got (``fly``'s Ctrl-C)."""

    @property
    def shown_url(self) -> str:
        """The vehicle's URL as the console and the field log name it."""
        return self.vehicle_url or self.url
