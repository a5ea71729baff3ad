"""Field logs: JSON Lines, one typed record per line, written crash-safe and read tolerantly.

Schema (version 1; docs/fieldlog.md describes every field). Each line is a JSON object with a
``kind``:

- ``header`` (first line): ``schema_version``, ``tool_version``, ``started_utc``, ``mission``
  (the validated mission file as a mapping), ``origin`` (lat_deg, lon_deg, alt_m).
- ``measurement``: one anchor: an RSSI reading at a waypoint paired with the vehicle position
  of that moment, or with continuous sampling one bin of readings (their means).
- ``reading``: with continuous sampling (``radio.sample_rate_hz`` > 0), every radio reading
  along the path with the position interpolated at its timestamp (a reader that predates it
  skips these lines and reads the rest).
- ``estimate``: one strategy x reference estimate after a measurement.
- ``event``: something that happened (connected, uploaded, armed, threshold_reached, ...).
- ``vehicle``: the vehicle's status, twice a second of vehicle time (at most ten a second) while
  telemetry comes (position, heading, ground speed, battery, link, flight mode), for the live
  view and CoT (a reader that predates it counts these lines as damaged and reads the rest).

The writer flushes every record, so a process killed at any moment leaves a log that is valid up
to its last complete line. It fsyncs every record but readings, which come at up to hundreds a
second and are fsynced in batches: at the first reading READING_SYNC_S after the last fsync, at
the next record of another kind, and at close; a power loss can take at most that much of them.
A measurement's estimates are fsynced together after the last. It never swallows an
``OSError``. The reader skips and
counts damaged lines (not JSON, no kind, a truncated last line) instead of failing.
"""

from __future__ import annotations

import json
import math
import os
import time
from collections.abc import Callable, Iterable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from types import TracebackType
from typing import IO, Any

from companion.errors import FieldLogError

SCHEMA_VERSION = 1
READING_SYNC_S = 0.2
"""Most seconds a flushed ``reading`` line waits for its fsync while readings keep coming."""


@dataclass(frozen=True, kw_only=True)
class Measurement:
    """An RSSI reading at a waypoint arrival. Position in WGS84 and mission ENU metres;
    ``t_mono_s`` from the companion's monotonic clock, ``t_utc`` ISO 8601."""

    waypoint_index: int
    t_mono_s: float
    t_utc: str
    lat_deg: float
    lon_deg: float
    alt_rel_m: float
    east_m: float
    north_m: float
    up_m: float
    rssi_dbm: float
    range_m: float
    samples: int
    flight_distance_m: float
    true_range_m: float | None = None


@dataclass(frozen=True, kw_only=True)
class Reading:
    """One radio reading of continuous sampling. ``t_mono_s`` is when the reading was taken
    (the companion's monotonic clock); the position (WGS84 and mission ENU metres) is the
    telemetry track interpolated at that time, ``position_age_s`` the distance in time to the
    nearest telemetry sample used (seconds). ``rssi_dbm`` is null for a lost reading,
    ``quality`` the driver's detection quality (null if none), ``kept`` False when the quality
    gate dropped it. ``flight_distance_m`` is the distance flown along the track so far."""

    t_mono_s: float
    lat_deg: float
    lon_deg: float
    alt_rel_m: float
    east_m: float
    north_m: float
    up_m: float
    rssi_dbm: float | None
    range_m: float | None
    position_age_s: float
    flight_distance_m: float
    quality: float | None = None
    kept: bool = True
    true_range_m: float | None = None


@dataclass(frozen=True, kw_only=True)
class Estimate:
    """One strategy x reference estimate after measurement ``measurement_index`` (0-based in
    the log). ``ok`` False means no fix (``no_fix`` names why) and no position."""

    measurement_index: int
    strategy: str
    reference: str
    primary: bool
    ok: bool
    held: bool
    no_fix: str | None
    east_m: float | None
    north_m: float | None
    up_m: float | None
    lat_deg: float | None
    lon_deg: float | None
    predicted_error_m: float | None = None
    true_error_m: float | None = None
    radius95_m: float | None = None
    """Radius (metres) of the circle about the estimate holding the emitter with probability
    0.95 (``LiveEstimate.radius95_m``); None in logs written before it and without a fix."""
    covariance_m2: list[list[float]] | None = None
    """The (east, north) 2 x 2 covariance (m^2) behind the radius; None where unknown."""
    predicted_by: str | None = None
    """``posterior`` or ``fit`` (the estimator's own covariance, ML-CH): where the radius and
    covariance come from."""
    crlb_m: float | None = None
    """The CRLB of the anchors the fix used (metres): a floor, never the error bar."""
    region: str | None = None
    """The 95 % region called against the survey (``bounded``, ``outside``, ``unbounded``,
    ``implausible``; docs/localization.md); only a bounded one has a radius. None in older
    logs."""
    towards: str | None = None
    """Compass point where an unbounded region runs out or the emitter lies (outside)."""
    beyond_m: float | None = None
    """Outside: the least distance beyond the survey's edge the region allows (metres)."""


@dataclass(frozen=True, kw_only=True)
class Event:
    """Something that happened during the flight; ``detail`` holds its data."""

    name: str
    t_mono_s: float
    t_utc: str
    detail: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True, kw_only=True)
class VehicleStatus:
    """The vehicle as telemetry last reported it. Position in WGS84 and mission ENU metres at
    ``t_mono_s`` (the companion's monotonic clock, when the position arrived); ``heading_deg``
    the vehicle's heading (degrees clockwise from true north), ``ground_speed_m_s`` its
    horizontal speed over the last positions (metres per second of vehicle time), battery
    remaining in percent; each null when the vehicle has not said. ``link`` is ``ok`` or
    ``lost`` (no position for ``companion.flight.watch.LINK_TIMEOUT_S``)."""

    t_mono_s: float
    t_utc: str
    lat_deg: float
    lon_deg: float
    alt_rel_m: float
    east_m: float
    north_m: float
    up_m: float
    heading_deg: float | None = None
    ground_speed_m_s: float | None = None
    battery_pct: float | None = None
    link: str = "ok"
    flight_mode: str | None = None


_KINDS: dict[str, type] = {"measurement": Measurement, "reading": Reading, "estimate": Estimate,
                           "event": Event, "vehicle": VehicleStatus}
Record = Measurement | Reading | Estimate | Event | VehicleStatus


def _kind(record: Record) -> str:
    return next(k for k, cls in _KINDS.items() if isinstance(record, cls))


def _clean(value: Any) -> Any:
    """JSON-safe value: NaN and inf become null."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _clean(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_clean(v) for v in value]
    return value


class FieldLogWriter:
    """Appends records to a new field log; use as a context manager.

    Every record is one line, flushed before :meth:`write` returns; fsynced too, except a
    reading, whose fsync may wait up to ``reading_sync_s`` (seconds of ``clock``) for the next
    record, and the records of one :meth:`write_all`, fsynced together.
    """

    def __init__(self, path: str | Path, header: dict[str, Any],
                 reading_sync_s: float = READING_SYNC_S,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._reading_sync_s, self._clock = reading_sync_s, clock
        self._file: IO[str] | None = self.path.open("x", encoding="utf-8")
        self._unsynced = False
        self._synced_s = clock()
        self._write_line({"kind": "header", "schema_version": SCHEMA_VERSION, **header})
        self._sync()

    def write(self, record: Record) -> None:
        """Append one record (durably, but for a reading's batched fsync)."""
        self._write_line(record)
        if not isinstance(record, Reading) or (
                self._clock() - self._synced_s >= self._reading_sync_s):
            self._sync()

    def write_all(self, records: Iterable[Record]) -> None:
        """Append records that belong together (a measurement's estimates), each line flushed,
        with one fsync after the last."""
        for record in records:
            self._write_line(record)
        self._sync()

    def _write_line(self, record: Record | dict[str, Any]) -> None:
        if self._file is None:
            raise FieldLogError(f"{self.path}: the log is closed")
        data = record if isinstance(record, dict) else {"kind": _kind(record), **asdict(record)}
        self._file.write(json.dumps(_clean(data), separators=(",", ":")) + "\n")
        self._file.flush()
        self._unsynced = True

    def _sync(self) -> None:
        assert self._file is not None
        os.fsync(self._file.fileno())
        self._unsynced, self._synced_s = False, self._clock()

    @property
    def unsynced(self) -> bool:
        """Lines are flushed but not yet fsynced (readings within their batch)."""
        return self._unsynced

    def close(self) -> None:
        """Fsync what is pending and close the file (idempotent)."""
        if self._file is not None:
            if self._unsynced:
                os.fsync(self._file.fileno())
            self._file.close()
            self._file = None

    def __enter__(self) -> FieldLogWriter:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()


@dataclass(frozen=True)
class FieldLog:
    """A field log as read: its header, records by kind, and how many lines were damaged."""

    path: Path
    header: dict[str, Any]
    measurements: list[Measurement]
    estimates: list[Estimate]
    events: list[Event]
    damaged_lines: int
    damaged_line_numbers: tuple[int, ...]
    readings: list[Reading] = field(default_factory=list)
    vehicle: list[VehicleStatus] = field(default_factory=list)


def parse_line(line: str) -> tuple[str, Any]:
    """One complete line's kind and its record (for ``header``, its fields as a dict).

    Raises ValueError for a damaged line: not JSON, not an object, no known ``kind``, or fields
    that do not fit its record."""
    try:
        data = json.loads(line)
    except ValueError:
        raise ValueError("damaged field-log line (not JSON)") from None
    return parse_fields(data)


def parse_fields(data: Any) -> tuple[str, Any]:
    """The kind and record of one line's JSON value (not changed); ValueError as
    :func:`parse_line`."""
    try:
        if not isinstance(data, dict):
            raise TypeError("not an object")
        fields = dict(data)
        kind = fields.pop("kind")
        if kind == "header":
            return kind, fields
        return kind, _KINDS[kind](**fields)
    except (ValueError, KeyError, TypeError, AttributeError) as e:
        raise ValueError(f"damaged field-log line ({type(e).__name__})") from None


def read_field_log(path: str | Path) -> FieldLog:
    """Read a field log, skipping and counting damaged lines.

    Raises FieldLogError when the file cannot be read, has no header, or has a schema version
    this reader does not know.
    """
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8", errors="replace")
    except OSError as e:
        raise FieldLogError(f"{p}: cannot read the field log ({e.strerror})") from None
    header: dict[str, Any] | None = None
    records: dict[str, list[Any]] = {k: [] for k in _KINDS}
    damaged: list[int] = []
    lines = text.split("\n")
    complete = lines[:-1] if not text.endswith("\n") else lines
    if not text.endswith("\n") and lines[-1].strip():
        damaged.append(len(lines))  # truncated last line: the writer was killed mid-line
    for number, line in enumerate(complete, start=1):
        if not line.strip():
            continue
        try:
            kind, record = parse_line(line)
            if kind == "header" and header is None:
                header = record
            else:
                records[kind].append(record)
        except (ValueError, KeyError):  # KeyError: a second header
            damaged.append(number)
    if header is None:
        raise FieldLogError(f"{p}: not a field log (no header line)")
    version = header.get("schema_version")
    if version != SCHEMA_VERSION:
        raise FieldLogError(f"{p}: schema_version {version!r} is not supported "
                            f"(this companion reads version {SCHEMA_VERSION})")
    return FieldLog(p, header, records["measurement"], records["estimate"], records["event"],
                    len(damaged), tuple(sorted(damaged)), records["reading"],
                    records["vehicle"])
