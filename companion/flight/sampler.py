"""Continuous sampling (``radio.sample_rate_hz`` > 0, docs/sampling.md): a reader task that reads
the radio at a fixed rate along the path, pairs each reading with the position interpolated from
the telemetry track at its timestamp, logs it as a ``reading`` record, and bins the kept ones by
metres of travel (:class:`~companion.localization.binning.TravelBinner`) into anchors.

Times are the companion's monotonic clock (seconds). A reading is stamped at the middle of its
read call. It is paired as soon as telemetry at or after its stamp has arrived (interpolation
between the two reports around it), or, when none has after ``pairing_wait_s``, with the newest
report extrapolated at its velocity for at most ``max_extrapolation_s`` and held beyond.
``position_age_s`` is the time from the stamp to the nearest report used. A reading whose
position is older than ``max_position_age_s`` is logged but not kept, like one below
``radio.min_quality``. Those bounds are vehicle seconds divided by the time scale (the stub's
speedup), so that they are the same distance flown in a rehearsal as in the field.

Cost: each reading is O(1) amortised (a bisection in a bounded buffer, one log line, one binner
step); a closed bin is handed on (``emit``) and costs the reader nothing more.
"""

from __future__ import annotations

import asyncio
import bisect
import math
import time
from collections import deque
from collections.abc import Awaitable, Callable
from dataclasses import dataclass

import numpy as np

from companion.channel import PathLossModel
from companion.config import Radio
from companion.fieldlog import Reading
from companion.flight.types import EventLog
from companion.localization.binning import TravelBin, TravelBinner
from companion.radio.driver import RadioDriver, RadioReading

MAX_WALL_RATE_HZ = 250.0
"""Most readings per companion second: a rehearsal at speedup X asks for X times the field rate
(the same readings per metre); beyond this it gets fewer (as the stub caps its telemetry at
250 Hz of wall time)."""
PAIRING_WAIT_S = 0.5
"""Vehicle seconds a reading waits for telemetry newer than itself before it is extrapolated."""
MAX_EXTRAPOLATION_S = 0.5
"""Vehicle seconds past the newest report a position is extrapolated; beyond, it is held."""
MAX_POSITION_AGE_S = 1.0
"""Vehicle seconds: a reading whose position is older is logged with ``kept: false``."""
BUFFER_REPORTS = 1024
"""Position reports kept for pairing: 4 s at the stub's 250 Hz, 100 s at a field 10 Hz."""


@dataclass(frozen=True, kw_only=True)
class TrackPoint:
    """A position on the telemetry track at some time: ENU metres about the mission origin,
    WGS84 degrees, altitude above home (metres), and ``age_s``, the time (seconds) from that
    moment to the nearest report used."""

    enu_m: tuple[float, float, float]
    lat_deg: float
    lon_deg: float
    alt_rel_m: float
    age_s: float


class PositionBuffer:
    """The last ``capacity`` position reports with their arrival times, linearly interpolated.

    Reports must come in time order (they are stamped on arrival). Queries after the newest
    report extrapolate it at the velocity over the last ``max_extrapolation_s`` (robust to
    reports that arrive bunched) for at most ``max_extrapolation_s``, then hold; queries before
    the oldest hold the oldest.
    """

    def __init__(self, capacity: int = BUFFER_REPORTS, max_extrapolation_s: float = 0.5) -> None:
        if capacity < 2:
            raise ValueError("capacity must be >= 2")
        self.capacity = capacity
        self.max_extrapolation_s = max_extrapolation_s
        self._t: list[float] = []
        self._rows: list[np.ndarray] = []  # east, north, up, lat, lon, alt_rel

    def __len__(self) -> int:
        return len(self._t)

    @property
    def newest_s(self) -> float | None:
        """Arrival time of the newest report (seconds), None when empty."""
        return self._t[-1] if self._t else None

    def append(self, t_mono_s: float, enu_m: tuple[float, float, float], lat_deg: float,
               lon_deg: float, alt_rel_m: float) -> None:
        """Add a report; an out-of-order one (older than the newest) is dropped. The oldest
        go once there are twice ``capacity`` (amortised O(1))."""
        if self._t and t_mono_s < self._t[-1]:
            return
        self._t.append(t_mono_s)
        self._rows.append(np.array([*enu_m, lat_deg, lon_deg, alt_rel_m]))
        if len(self._t) >= 2 * self.capacity:
            del self._t[: self.capacity], self._rows[: self.capacity]

    def at(self, t_mono_s: float) -> TrackPoint | None:
        """The position at ``t_mono_s`` (seconds); None before any report."""
        n = len(self._t)
        if n == 0:
            return None
        i = bisect.bisect_right(self._t, t_mono_s)  # reports [0, i) are at or before t
        if i == 0:
            return _point(self._rows[0], self._t[0] - t_mono_s)
        if i == n:
            return self._extrapolate(t_mono_s)
        t_a, t_b = self._t[i - 1], self._t[i]
        w = (t_mono_s - t_a) / (t_b - t_a)  # t_b > t_mono_s >= t_a
        row = self._rows[i - 1] + w * (self._rows[i] - self._rows[i - 1])
        return _point(row, min(t_mono_s - t_a, t_b - t_mono_s))

    def _extrapolate(self, t_mono_s: float) -> TrackPoint:
        t_n, newest = self._t[-1], self._rows[-1]
        ahead = min(t_mono_s - t_n, self.max_extrapolation_s)
        # the velocity over a baseline of max_extrapolation_s (or all there is), not over the
        # last two reports, which may have arrived bunched microseconds apart
        k = max(bisect.bisect_right(self._t, t_n - self.max_extrapolation_s) - 1, 0)
        span = t_n - self._t[k]
        row = newest if ahead <= 0 or span <= 0 else (
            newest + (newest - self._rows[k]) * (ahead / span))
        return _point(row, t_mono_s - t_n)


def _point(row: np.ndarray, age_s: float) -> TrackPoint:
    return TrackPoint(enu_m=(float(row[0]), float(row[1]), float(row[2])),
                      lat_deg=float(row[3]), lon_deg=float(row[4]), alt_rel_m=float(row[5]),
                      age_s=float(age_s))


@dataclass(frozen=True, kw_only=True)
class SamplingSettings:
    """How the reader runs, in companion seconds: ``rate_hz`` readings per second, each of
    ``samples`` samples over ``dwell_s`` within ``read_timeout_s``; the quality gate
    ``min_quality`` (None: none); ``bin_m`` metres of travel per anchor; the pairing bounds
    (module docstring)."""

    rate_hz: float
    samples: int
    dwell_s: float
    read_timeout_s: float
    min_quality: float | None
    bin_m: float
    pairing_wait_s: float
    max_extrapolation_s: float
    max_position_age_s: float

    @classmethod
    def for_flight(cls, radio: Radio, bin_m: float, time_scale: float) -> SamplingSettings:
        """The mission's settings for a vehicle flying ``time_scale`` vehicle seconds per
        companion second (a stub's speedup; 1 in the field): the rate scaled by it (so the
        readings per metre are the field's) up to MAX_WALL_RATE_HZ, the bounds divided by it."""
        return cls(rate_hz=min(radio.sample_rate_hz * time_scale, MAX_WALL_RATE_HZ),
                   samples=radio.samples_per_reading, dwell_s=radio.dwell_s,
                   read_timeout_s=radio.read_timeout_s + radio.dwell_s,
                   min_quality=radio.min_quality, bin_m=bin_m,
                   pairing_wait_s=PAIRING_WAIT_S / time_scale,
                   max_extrapolation_s=MAX_EXTRAPOLATION_S / time_scale,
                   max_position_age_s=MAX_POSITION_AGE_S / time_scale)


@dataclass(frozen=True, kw_only=True)
class SampledBin:
    """A closed bin as one anchor: the mean position of its kept readings (ENU metres, WGS84
    degrees, metres above home), their dB-mean RSSI (dBm) and geometric-mean range (metres,
    eq. (1) inverted: the same mean), ``readings`` kept readings in it, their mean time
    ``t_mono_s``, the travel at its last reading ``flight_distance_m`` (metres) and the
    companion time it closed ``closed_s`` (seconds)."""

    position_enu_m: tuple[float, float, float]
    lat_deg: float
    lon_deg: float
    alt_rel_m: float
    rssi_dbm: float
    range_m: float
    readings: int
    t_mono_s: float
    flight_distance_m: float
    closed_s: float


class _BinSums:
    """What the binner does not sum for a bin: RSSI, time and WGS84 of its kept readings."""

    def __init__(self) -> None:
        self.values = np.zeros(5)  # rssi_dbm, t_mono_s, lat, lon, alt_rel
        self.count = 0
        self.last_travel_m = 0.0

    def add(self, rssi_dbm: float, t_mono_s: float, point: TrackPoint, travel_m: float) -> None:
        self.values += (rssi_dbm, t_mono_s, point.lat_deg, point.lon_deg, point.alt_rel_m)
        self.count += 1
        self.last_travel_m = travel_m


class Sampler:
    """The continuous reader: :meth:`run` is its task; :meth:`start` and :meth:`stop` bracket the
    sampled path (the runner starts it at the first waypoint arrival and stops it at the last).

    ``write`` logs a reading, ``emit`` hands on a closed bin, ``event`` logs radio failures and
    the start and stop of sampling; ``clock`` and ``sleep`` can be replaced to run on a fake
    clock.
    """

    def __init__(self, *, radio: RadioDriver, settings: SamplingSettings, buffer: PositionBuffer,
                 channel: PathLossModel, truth_enu_m: np.ndarray | None,
                 write: Callable[[Reading], None], emit: Callable[[SampledBin], None],
                 event: EventLog, clock: Callable[[], float] = time.monotonic,
                 sleep: Callable[[float], Awaitable[None]] = asyncio.sleep) -> None:
        self.radio, self.settings, self.buffer, self.channel = radio, settings, buffer, channel
        self.truth = truth_enu_m
        self._write, self._emit, self._event = write, emit, event
        self._clock, self._sleep = clock, sleep
        self._binner = TravelBinner(settings.bin_m)
        self._sums = _BinSums()
        self._pending: deque[tuple[float, RadioReading]] = deque()
        self._active = asyncio.Event()
        self._next_s = 0.0
        self._failed = 0
        self.readings = 0
        self.kept = 0
        self.bins = 0
        self.skipped_slots = 0
        """Read slots passed while a read or the event loop ran late, or without a position."""

    @property
    def active(self) -> bool:
        """Between :meth:`start` and :meth:`stop`."""
        return self._active.is_set()

    def start(self) -> None:
        """Begin (or resume) reading now; nothing if already reading."""
        if self.active:
            return
        self._next_s = self._clock()
        self._active.set()
        s = self.settings
        self._event("sampling_started", rate_hz=s.rate_hz, bin_m=s.bin_m,
                    min_quality=s.min_quality)

    def stop(self) -> None:
        """Stop reading: pair every reading still waiting for telemetry now and close the open
        bin (both emitted as usual). A read under way when it is called is dropped."""
        if not self.active:
            return
        self._active.clear()
        self._pair(math.inf)
        last = self._binner.flush()
        if last is not None:
            self._emit(self._close(last))
        self._sums = _BinSums()
        self._event("sampling_stopped", readings=self.readings, kept=self.kept, bins=self.bins,
                    skipped_slots=self.skipped_slots)

    async def run(self) -> None:
        """Read at ``rate_hz`` while active: slot k at start + k / rate; slots that pass while
        a read runs late are skipped (counted), never made up in a burst."""
        period = 1.0 / self.settings.rate_hz
        while True:
            await self._active.wait()
            wait_s = self._next_s - self._clock()
            if wait_s > 0:
                await self._sleep(wait_s)
                if not self.active:
                    continue
            await self._read_once()
            now = self._clock()
            self._pair(now)
            missed = max(0, math.floor((now - self._next_s) / period))
            self.skipped_slots += missed
            self._next_s += (missed + 1) * period

    async def _read_once(self) -> None:
        s = self.settings
        t0 = self._clock()
        here = self.buffer.at(t0)
        if here is None:
            self.skipped_slots += 1
            return
        try:
            async with asyncio.timeout(s.read_timeout_s):
                reading = await self.radio.read(here.enu_m, s.samples, s.dwell_s)
        except TimeoutError:
            self._failure("radio_timeout")
            return
        except Exception as e:  # a third-party driver failing must not end the flight
            self._failure("radio_error", error=f"{type(e).__name__}: {e}")
            return
        if not self.active:
            return
        if self._failed:
            self._event("radio_recovered", failed_reads=self._failed)
            self._failed = 0
        self._pending.append((0.5 * (t0 + self._clock()), reading))

    def _failure(self, name: str, **detail: str) -> None:
        """One event per run of failed reads (at 30 Hz a dead receiver would flood the log);
        ``radio_recovered`` counts them when a read succeeds again."""
        if not self._failed:
            self._event(name, **detail)
        self._failed += 1

    def _pair(self, now_s: float) -> None:
        """Log every waiting reading the telemetry now covers, or that waited long enough."""
        newest = self.buffer.newest_s
        while self._pending:
            t, reading = self._pending[0]
            if (newest is None or t > newest) and now_s - t < self.settings.pairing_wait_s:
                return
            self._pending.popleft()
            self._log(t, reading)

    def _log(self, t_mono_s: float, reading: RadioReading) -> None:
        s = self.settings
        point = self.buffer.at(t_mono_s)
        assert point is not None  # the read was given a position from the same buffer
        range_m = float(self.channel.distance_m(reading.rssi_dbm)) if reading.usable else None
        quality_ok = (s.min_quality is None or reading.quality is None
                      or reading.quality >= s.min_quality)
        kept = range_m is not None and quality_ok and point.age_s <= s.max_position_age_s
        closed = self._binner.add(point.enu_m,
                                 range_m if kept and range_m is not None else math.nan)
        if closed is not None:
            self._emit(self._close(closed))
        travel_m = self._binner.travel_m
        if kept:
            self._sums.add(reading.rssi_dbm, t_mono_s, point, travel_m)
            self.kept += 1
        self.readings += 1
        true_range = (None if self.truth is None
                      else float(np.linalg.norm(np.asarray(point.enu_m) - self.truth)))
        rssi = reading.rssi_dbm
        self._write(Reading(
            t_mono_s=t_mono_s, lat_deg=point.lat_deg, lon_deg=point.lon_deg,
            alt_rel_m=point.alt_rel_m, east_m=point.enu_m[0], north_m=point.enu_m[1],
            up_m=point.enu_m[2], rssi_dbm=rssi if math.isfinite(rssi) else None,
            range_m=range_m, position_age_s=point.age_s, flight_distance_m=travel_m,
            quality=reading.quality, kept=kept, true_range_m=true_range))

    def _close(self, closed: TravelBin) -> SampledBin:
        sums = self._sums
        assert sums.count == closed.readings  # the binner and these sums saw the same readings
        rssi, t, lat, lon, alt_rel = sums.values / sums.count
        self._sums = _BinSums()
        self.bins += 1
        return SampledBin(position_enu_m=closed.position_enu_m, lat_deg=float(lat),
                          lon_deg=float(lon), alt_rel_m=float(alt_rel), rssi_dbm=float(rssi),
                          range_m=closed.range_m, readings=closed.readings, t_mono_s=float(t),
                          flight_distance_m=sums.last_travel_m, closed_s=self._clock())
