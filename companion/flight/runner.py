"""The live loop: telemetry -> waypoint arrival -> RSSI -> every strategy -> field log.

One ``asyncio.TaskGroup`` owns the position reader, the link and state watchers, the tasks of
the control mode (companion.flight.control: they announce arrivals), with continuous sampling
the radio reader (companion.flight.sampler), and the measurement consumer. An arrival is a
waypoint of the current segment (companion.flight.search) the vehicle has reached; its
measurement is taken at the recorded position closest to that waypoint since the segment began
(so an arrival noticed late, after a telemetry gap or a progress jump, is still placed where the
vehicle was). A radio that raises, times out or returns NaN or a
saturated value gives a logged event and no measurement; the flight goes on. In active search
(``search.mode: active``) a measurement can replace the segment: the pattern around the
estimate, or after a fallback the rest of the lawnmower; the control mode takes it up (mission
control uploads it mid-flight, guided control flies it as gotos).

With continuous sampling (``radio.sample_rate_hz`` > 0, docs/sampling.md) no reading is taken at
an arrival: the reader samples from the first arrival to the last, and each bin of
``localization.bin_m`` metres of travel it closes is the measurement, logged and localized as a
waypoint's is (``waypoint_index`` the waypoint flown towards). Arrivals still drive the mission,
its events and its end; bins and arrivals reach the consumer through one queue, in order.

The records logged and the line printed per measurement are built by companion.flight.records;
what the flight produced is a companion.flight.summary.FlightSummary.
"""

from __future__ import annotations

import asyncio
import functools
import logging
import math
import time
from collections.abc import Awaitable, Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from companion.config import Mission
from companion.errors import ConfigError, VehicleError
from companion.fieldlog import Event, FieldLogWriter, Measurement
from companion.flight.control.base import Arrival, ControlMode
from companion.flight.control.guided import GuidedControl
from companion.flight.control.mission import MissionControl
from companion.flight.control.observe import ObserveControl
from companion.flight.estimator_process import EstimatorProcess
from companion.flight.localizer import LiveEstimate, LiveLocalizer
from companion.flight.options import Control, FlightOptions
from companion.flight.records import (
    bin_measurement,
    estimate_record,
    flight_header,
    phase_line,
    progress_line,
    threshold_error_m,
    utc_now,
    waypoint_measurement,
)
from companion.flight.sampler import (
    BUFFER_REPORTS,
    PositionBuffer,
    SampledBin,
    Sampler,
    SamplingSettings,
)
from companion.flight.search import Change, SearchPlan, Segment
from companion.flight.status import LiveStatus, log_status
from companion.flight.summary import FlightSummary, ResultFollower
from companion.flight.track import PositionTrack, nearest_at_altitude
from companion.flight.types import Home
from companion.flight.vehicle import MavsdkVehicle
from companion.flight.watch import watch_link, watch_state
from companion.flight.waypoints import plan_waypoints, position_enu_m, resolve_origin
from companion.geo import GeoOrigin, wgs84_to_enu
from companion.localization import REFERENCES, STRATEGIES
from companion.localization.area import AreaBox
from companion.mission import area_corners_enu_m
from companion.radio import RadioDriver, make_driver
from companion.radio.driver import RadioContext

log = logging.getLogger(__name__)

MISSED_FACTOR = 3.0
"""A waypoint whose closest recorded position is farther than MISSED_FACTOR x the acceptance
radius (at least MISSED_MIN_M) was passed without telemetry: reported, not measured."""
MISSED_MIN_M = 10.0


CONTROLS: dict[Control, type[ControlMode]] = {
    "mission": MissionControl, "guided": GuidedControl, "observe": ObserveControl}


@dataclass(frozen=True)
class _SegmentEnd:
    """Queued after the last bins of a segment whose last waypoint has been reached."""

    segment: Segment


@dataclass(frozen=True)
class _Logged:
    """A measurement on disk, waiting for its estimates: the ``index``-th of the flight, taken
    after waypoint ``position`` of ``segment`` (the search's rules apply after it while that
    segment is flown), logged at ``logged_s`` (monotonic seconds)."""

    segment: Segment
    position: int
    measurement: Measurement
    index: int
    logged_s: float


class _Flight:
    """State of one flight; :meth:`run` is the TaskGroup."""

    def __init__(self, mission: Mission, options: FlightOptions, vehicle: MavsdkVehicle,
                 radio: RadioDriver, writer: FieldLogWriter, console: Callable[[str], None],
                 enu: np.ndarray, home: Home, origin: GeoOrigin,
                 estimators: EstimatorProcess) -> None:
        self.mission, self.options, self.vehicle = mission, options, vehicle
        self.radio, self.writer, self.console = radio, writer, console
        self.enu, self.home, self.origin = enu, home, origin
        search = mission.search
        self.plan = SearchPlan(
            enu, search.active() if search.mode == "active" else None,
            AreaBox.from_corners(area_corners_enu_m(mission.survey.area())),
            mission.flight.altitude_m,
            wgs84_to_enu(home.lat_deg, home.lon_deg, origin.alt_m, origin),
            mission.flight.max_distance_from_home_m, origin, time.monotonic(),
            mission.localization.min_anchor_spread_m)
        loc = mission.localization
        channel = mission.radio.channel()
        self.estimators = estimators
        self.truth = (np.asarray(mission.radio.simulated_target_enu_m)
                      if getattr(radio, "knows_truth", False) else None)
        self.positions = PositionTrack()
        self.work: asyncio.Queue[Arrival | SampledBin | _SegmentEnd] = asyncio.Queue()
        self.logged: asyncio.Queue[_Logged] = asyncio.Queue()
        self.sampler: Sampler | None = None
        if mission.radio.sample_rate_hz > 0:
            settings = SamplingSettings.for_flight(mission.radio, loc.bin_m, options.time_scale)
            self.sampler = Sampler(
                radio=radio, settings=settings,
                buffer=PositionBuffer(BUFFER_REPORTS, settings.max_extrapolation_s),
                channel=channel, truth_enu_m=self.truth, write=writer.write,
                emit=self.work.put_nowait, event=self.event)
        self._position_seen = asyncio.Event()
        self.status = LiveStatus(options.time_scale)
        self.radio_timed_out_s = -math.inf  # monotonic s of the last radio timeout
        self.summary = FlightSummary(log_path=options.log_path, waypoints=len(enu))
        self._phases: set[str] = set()
        self.results = ResultFollower(origin, loc.threshold_m, self.truth)
        self.control = CONTROLS[options.control](
            vehicle=vehicle, plan=self.plan, flight=mission.flight, origin=origin, home=home,
            arrivals=self.work, event=self.event)

    def event(self, name: str, **detail: Any) -> None:
        """Log an event to the field log and the summary."""
        self.writer.write(Event(name=name, t_mono_s=time.monotonic(), t_utc=utc_now(),
                                detail=detail))
        self.summary.events.append(name)
        log.info("event %s %s", name, detail)
        if self.summary.measurements == 0 and name not in self._phases:
            line = phase_line(name, detail)  # the steps before the first waypoint, once each
            if line is not None:
                self._phases.add(name)
                self.console(line)

    async def read_positions(self) -> None:
        """Keep the recent position track."""
        async for p in self.vehicle.positions():
            enu = position_enu_m(p, self.origin, self.home)
            self.positions.append(p, enu)
            self.status.update_position(p, enu)
            if self.sampler is not None:
                self.sampler.buffer.append(p.t_mono_s, enu, p.lat_deg, p.lon_deg, p.alt_rel_m)
            self._position_seen.set()

    async def measure(self) -> None:
        """Consume arrivals until the last waypoint of the last segment: read the radio and
        log the measurement at once (where the vehicle is now, whatever the estimators are
        doing); :meth:`estimate` localizes the logged ones in order. Arrivals of a segment
        already replaced are dropped (the rules of the search name the waypoints measured, so
        that the simulation can reproduce them). The flight ends once the last segment's
        measurements are all estimated and none of those estimates changed the plan.

        With continuous sampling an arrival starts the reader (the first) and moves the
        waypoint flown towards on; bins are measured as they come; at the last arrival the
        reader stops, and the flight ends after its last bins unless one of them changed the
        plan (then the reader resumes on the new segment)."""
        while len(self.plan.segment):
            item = await self.work.get()
            if isinstance(item, SampledBin):
                self.measure_bin(item)
                continue
            if isinstance(item, _SegmentEnd):
                await self.logged.join()
                if self.plan.segment is item.segment:
                    return
                assert self.sampler is not None
                self.sampler.start()
                continue
            seg = item.segment
            if seg is not self.plan.segment:
                continue
            seg.consumed += 1
            if self.sampler is not None:
                self.sampler.start()
            else:
                await self.measure_at(seg, item.position)
            if self.plan.segment is seg and seg.consumed == len(seg):
                if self.sampler is None:
                    await self.logged.join()
                    if self.plan.segment is seg:
                        return
                    continue  # a late estimate re-planned: fly the new segment
                self.sampler.stop()  # its last bins are queued before the end
                self.work.put_nowait(_SegmentEnd(seg))
        if self.sampler is not None:  # a fallback with no waypoint left
            self.sampler.stop()

    def measure_bin(self, b: SampledBin) -> None:
        """One bin of continuous readings as a measurement, logged under the waypoint flown
        towards; the search's rules see the last one reached."""
        seg = self.plan.segment
        towards = min(seg.consumed, len(seg) - 1)
        self.record(seg, max(seg.consumed - 1, 0),
                    bin_measurement(b, seg.indices[towards], self.truth), b.closed_s)

    async def measure_at(self, seg: Segment, position: int) -> bool:
        """One waypoint's measurement and every strategy's estimate; False if none was taken.

        The position is the recorded one nearest (in 3D, up as the height above home) to the
        waypoint since the segment began, at its altitude (companion.flight.track): on a survey
        that starts above home, the climb passes under the first waypoint and must not count
        as there, nor an earlier pass near a pattern waypoint. Once the
        autopilot has ended the segment, the readings left are taken until one times out;
        the waypoints after it are logged missed unread (no waiting on a silent radio)."""
        index = seg.indices[position]
        waypoint = tuple(seg.enu_m[position])
        closest = await nearest_at_altitude(self.positions, waypoint, seg.since_s)
        if closest is None:
            self.event("no_position", waypoint_index=index)
            return False
        pos, enu, off_m = closest.report, closest.enu_m, closest.distance_m
        if off_m > max(MISSED_FACTOR * self.mission.flight.acceptance_radius_m, MISSED_MIN_M):
            passed = self.positions.nearest(waypoint, seg.since_s)
            assert passed is not None
            self.event("waypoint_missed", waypoint_index=index, closest_position_m=off_m,
                       closest_any_height_m=passed.distance_m,
                       closest_up_m=passed.report.alt_rel_m)
            return False
        radio = self.mission.radio
        if seg.ended_s is not None and self.radio_timed_out_s >= seg.ended_s:
            self.event("waypoint_missed", waypoint_index=index, closest_position_m=off_m,
                       reason="mission_ended")
            return False
        try:
            async with asyncio.timeout(radio.read_timeout_s + radio.dwell_s):
                reading = await self.radio.read(enu, radio.samples_per_reading, radio.dwell_s)
        except TimeoutError:
            self.radio_timed_out_s = time.monotonic()
            self.event("radio_timeout", waypoint_index=index)
            return False
        except Exception as e:  # a third-party driver failing must not end the flight
            self.event("radio_error", waypoint_index=index, error=f"{type(e).__name__}: {e}")
            return False
        if not reading.usable:
            self.event("no_reading", waypoint_index=index, rssi_dbm=reading.rssi_dbm,
                       saturated=reading.saturated)
            return False
        range_m = float(radio.channel().distance_m(reading.rssi_dbm))
        self.record(seg, position, waypoint_measurement(
            waypoint_index=index, position=pos, enu_m=enu, reading=reading, range_m=range_m,
            flight_distance_m=float(seg.distance_m[position]), truth_enu_m=self.truth),
            pos.t_mono_s)
        return True

    def record(self, seg: Segment, position: int, m: Measurement, since_s: float) -> None:
        """Log a measurement and queue it for :meth:`estimate`; the latency kept is from
        ``since_s`` (monotonic seconds: the arrival of its position, or a bin's close) to
        now."""
        self.writer.write(m)
        now_s = time.monotonic()
        self.summary.latencies_s.append(now_s - since_s)
        self.logged.put_nowait(_Logged(seg, position, m, self.summary.measurements, now_s))
        self.summary.measurements += 1

    async def estimate(self) -> None:
        """Localize the logged measurements in order, for ever (the TaskGroup cancels it once
        the last is done)."""
        while True:
            logged = await self.logged.get()
            try:
                await self.localize(logged)
            finally:
                self.logged.task_done()

    async def localize(self, logged: _Logged) -> None:
        """Run every strategy on a logged measurement (in the estimators' process, so the
        telemetry and radio readers keep up), log and print the estimates, and, while its
        segment is flown, apply the search's rules as after its waypoint."""
        m, measurement_index, seg = logged.measurement, logged.index, logged.segment
        estimates = await self.estimators.add((m.east_m, m.north_m, m.up_m), m.range_m)
        self.writer.write_all(estimate_record(measurement_index, est, self.origin, self.truth)
                              for est in estimates)
        self.summary.estimate_lags_s.append(time.monotonic() - logged.logged_s)
        self.summary.final = estimates
        self.summary.result = self.results.add(estimates[0], m.flight_distance_m)
        self._report(m.waypoint_index, measurement_index, m.flight_distance_m, m.rssi_dbm,
                     estimates[0])
        if seg is not self.plan.segment:
            return  # measured while an earlier estimate was replacing its segment
        change = self.plan.after_measurement(logged.position, estimates[0], measurement_index,
                                             time.monotonic(), flown=seg.consumed - 1)
        if change is not None:
            await self.fly_segment(change)

    async def fly_segment(self, change: Change) -> None:
        """Log a re-plan or fallback and fly the new segment: uploaded mid-flight in mission
        control, taken up by the goto loop in guided control."""
        self.plan.change(change.segment)
        self.event(change.event, **change.detail)
        self.console(change.console)
        await self.control.take_up(change.segment)

    def _report(self, index: int, measurement_index: int, distance_m: float, rssi_dbm: float,
                primary: LiveEstimate) -> None:
        """Log ``threshold_reached`` the first time the primary's error drops below theta, and
        print the measurement's line."""
        error, source = threshold_error_m(primary, self.truth)
        threshold = self.mission.localization.threshold_m
        if (error is not None and error < threshold
                and self.summary.threshold_measurement is None):
            self.summary.threshold_measurement = measurement_index
            self.event("threshold_reached", waypoint_index=index,
                       measurement_index=measurement_index, error_m=error, threshold_m=threshold,
                       source=source, flight_distance_m=distance_m)
        self.console(progress_line(index, self.plan.planned_waypoints, distance_m, rssi_dbm,
                                   primary, self.truth, bin_number=None if self.sampler is None
                                   else measurement_index + 1))

    async def run(self, start: Awaitable[None]) -> None:
        """The TaskGroup: the position reader, then ``start`` (the control mode's: upload, arm,
        start; the track fills meanwhile, so waypoints passed while a start is retried are
        measured from it), then the arrival source of the control mode, the measurement
        consumer and the estimator behind it.

        A failure inside is re-raised as itself, not as an ExceptionGroup, so the CLI can turn
        it into one line; the timeout covers the whole group."""
        try:
            async with asyncio.timeout(self.options.mission_timeout_s), \
                    asyncio.TaskGroup() as tg:
                readers = [tg.create_task(self.read_positions())]
                await start
                readers += [tg.create_task(log_status(self.status, self.writer.write,
                                                      self.vehicle.heading_deg)),
                            tg.create_task(watch_link(self._position_seen, self.event,
                                                      self.status)),
                            tg.create_task(watch_state(self.vehicle, self.event, self.status))]
                readers += [tg.create_task(task) for task in self.control.tasks()]
                readers.append(tg.create_task(self.estimate()))
                if self.sampler is not None:
                    readers.append(tg.create_task(self.sampler.run()))
                if self.options.link_events is not None:
                    readers.append(tg.create_task(self.options.link_events(self.event)))
                await self.measure()
                for task in readers:
                    task.cancel()
        except ExceptionGroup as group:
            raise group.exceptions[0] from group


def live_localizer(mission: Mission, options: FlightOptions) -> Callable[[], LiveLocalizer]:
    """What builds the flight's localizer (every strategy x reference, the options' primary)
    in the estimators' process: a partial, so it pickles."""
    loc, channel = mission.localization, mission.radio.channel()
    return functools.partial(LiveLocalizer, tuple(STRATEGIES), REFERENCES,
                             (options.strategy, options.reference), mission.solver(),
                             loc.target_up_m, channel.exponent, channel.shadowing_sigma_db,
                             mission.domain())


def radio_for(mission: Mission) -> RadioDriver:
    """The radio driver the mission names, built with its options."""
    radio_cfg = mission.radio
    context = RadioContext(channel=radio_cfg.channel(),
                           target_enu_m=radio_cfg.simulated_target_enu_m,
                           seed=mission.simulation.seed, world=radio_cfg.world())
    return make_driver(radio_cfg.driver, dict(radio_cfg.options), context)


async def fly(mission: Mission, options: FlightOptions,
              console: Callable[[str], None] = print,
              radio: RadioDriver | None = None) -> FlightSummary:
    """Plan, upload, fly the mission and localize live; writes the field log.

    ``radio`` overrides the mission's driver (an instance already built)."""
    if mission.search.mode == "active" and not CONTROLS[options.control].can_replan:
        raise ConfigError("search.mode", f"active search re-plans the flight, which "
                                         f"{options.control} control cannot; use --control "
                                         "mission or guided")
    radio = radio or radio_for(mission)
    try:
        # the estimators' process, its compiled solvers loaded, before the vehicle streams
        async with EstimatorProcess(live_localizer(mission, options)) as estimators:
            console(f"connecting to {options.shown_url} (up to {options.connect_timeout_s:g} s)")
            async with MavsdkVehicle(options.url, options.connect_timeout_s,
                                     take_over=options.take_over or options.control == "observe",
                                     shown_url=options.shown_url) as vehicle:
                return await _fly_vehicle(mission, options, console, radio, estimators, vehicle)
    finally:
        await radio.close()


async def _fly_vehicle(mission: Mission, options: FlightOptions, console: Callable[[str], None],
                       radio: RadioDriver, estimators: EstimatorProcess,
                       vehicle: MavsdkVehicle) -> FlightSummary:
    """The flight on a connected vehicle: planned from its home once it is ready, then flown
    with the field log written as it goes (its last events say how it ended)."""
    home = await vehicle.wait_ready(awaiting=console)
    origin = resolve_origin(mission, home)
    enu, waypoints = plan_waypoints(mission, origin, home)
    header = flight_header(mission, origin, home, vehicle.autopilot.value, options.strategy,
                           options.reference, options.control)
    with FieldLogWriter(options.log_path, header) as writer:
        flight = _Flight(mission, options, vehicle, radio, writer, console, enu, home, origin,
                         estimators)
        if options.on_summary is not None:
            options.on_summary(flight.summary)
        flight.event("connected", url=options.shown_url, autopilot=vehicle.autopilot.value)
        try:
            await flight.run(flight.control.start(waypoints))
            flight.summary.waypoints = flight.plan.planned_waypoints
            flight.summary.skipped_waypoints = flight.plan.skipped_waypoints
            flight.summary.dropped_callbacks = vehicle.dropped_callbacks
            if flight.sampler is not None:
                flight.summary.readings = flight.sampler.readings
            flight.event("survey_complete", measurements=flight.summary.measurements,
                         search=flight.plan.phase)
            if flight.summary.result is not None:
                flight.event("result", **flight.summary.result.record())
            await flight.control.finish()
        except VehicleError as e:
            flight.event("error", error=str(e))
            raise
        except TimeoutError:
            flight.event("error", error="mission timed out")
            raise VehicleError(f"the survey did not finish within "
                               f"{options.mission_timeout_s:g} s") from None
        except asyncio.CancelledError:
            flight.event("stopped", reason="interrupted; the vehicle keeps its own failsafe "
                                           "behaviour")
            raise
        return flight.summary
