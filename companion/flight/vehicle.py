"""The vehicle adapter: the only module that imports mavsdk.

Connects as a ground station (a component id 1 client was seen never to find the vehicle
armable), uploads the survey the way each autopilot needs it, verifies it by downloading it
back, and exposes telemetry as async iterators of our own value types. Every MAVSDK error is
translated here into a :class:`~companion.errors.VehicleError` carrying the vehicle's reason.

PX4: ``MissionAsync`` with one item per waypoint. ArduPilot: ``MissionRawAsync`` with home at
seq 0 and a NAV_TAKEOFF at seq 1 (``MissionAsync`` would put the first waypoint at seq 0, which
ArduPilot overwrites with home), and the flow GUIDED, arm, takeoff, then AUTO.
"""

from __future__ import annotations

import asyncio
import logging
import math
import re
import sys
import time
from collections.abc import AsyncIterator, Callable, Sequence
from contextlib import AsyncExitStack
from types import TracebackType

from mavsdk import log_subscribe
from mavsdk.asyncio import ComponentType, Configuration, Mavsdk, MavsdkError
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.mission import MissionAsync, MissionItem, MissionPlan
from mavsdk.asyncio.plugins.mission_raw import MissionItem as RawItem
from mavsdk.asyncio.plugins.mission_raw import MissionRawAsync
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

from companion.errors import NeedsOptionError, VehicleError
from companion.flight import mavsdk_log
from companion.flight.fanout import Fanout
from companion.flight.mission_start import its_words, start_mission
from companion.flight.takeover import activity
from companion.flight.types import Autopilot, Home, MissionState, Position, Waypoint

log = logging.getLogger(__name__)

CONNECT_TIMEOUT_S = 30.0
READY_TIMEOUT_S = 60.0
"""How long (wall seconds) a vehicle just powered up or a SITL just started is given to report
global position, home and armable: real PX4 needs about 7 s of its own time after a cold
start (docs/sitl_stub.md)."""
COMMAND_TIMEOUT_S = 30.0
UPLOAD_TIMEOUT_S = 120.0
UPLOAD_ATTEMPTS = 3
_RETRIED_TRANSFER = re.compile(r"\b(TIMEOUT|TRANSFER_CANCELLED)\b")
FIRST_VALUE_WAIT_S = 3.0
"""How long (wall seconds) :meth:`MavsdkVehicle.first_value` waits for the vehicle's own
report (armed and mode come in every heartbeat, at least 1 Hz)."""

GIL_SWITCH_INTERVAL_S = 0.001
"""Python's thread switch interval while a vehicle is open. MAVSDK calls Python back on its
own thread, which must take the GIL from the event loop's thread: while that one runs Python
(the estimators), it gets it once per interval. At Python's default 5 ms that is 200 callbacks
a second, fewer than PX4's position stream alone at a 20x simulator, and MAVSDK drops what
queues beyond about a hundred; at 1 ms a 3 s busy loop was seen to drop none."""

MAV_FRAME_GLOBAL = 0
MAV_FRAME_GLOBAL_RELATIVE_ALT = 3
MAV_CMD_NAV_WAYPOINT = 16
MAV_CMD_NAV_TAKEOFF = 22


PX4_STREAMS_NOT_NEEDED = ("attitude_euler", "attitude_quaternion", "imu", "odometry",
                          "position_velocity_ned", "altitude", "fixedwing_metrics")
"""PX4 streams these fast on its MAVSDK link (ATTITUDE, ATTITUDE_QUATERNION, HIGHRES_IMU,
ODOMETRY, LOCAL_POSITION_NED, ALTITUDE, VFR_HUD): nothing here reads them, so they are lowered
to NOT_NEEDED_RATE_HZ. TIMESYNC, which MAVSDK itself uses, has no setter and is left alone."""
NOT_NEEDED_RATE_HZ = 1.0
NEEDED_RATES_HZ = {"position": 10.0, "health": 2.0, "home": 1.0, "landed_state": 2.0,
                   "in_air": 2.0, "gps_info": 1.0, "battery": 1.0}
"""What the flight reads, in Hz of the vehicle's own time (a sped-up simulator multiplies
them): positions 1 m apart at 10 m/s for the track, the rest for the watchers and health."""


def _refused(what: str, error: MavsdkError) -> VehicleError:
    """A MAVSDK error as a VehicleError: a plugin's error holds its result enum, whose name it
    carries (its text is "RESULT; origin: call(); params: (...)"); any other has none."""
    result = getattr(getattr(error, "result", None), "name", None)
    return VehicleError(f"{what} failed: {str(error).split('; origin:')[0]}",
                        result=result if isinstance(result, str) else None)


class MavsdkVehicle:
    """One autopilot over MAVSDK; an async context manager (``async with``)."""

    def __init__(self, url: str, connect_timeout_s: float = CONNECT_TIMEOUT_S, *,
                 take_over: bool = True, shown_url: str | None = None) -> None:
        """``take_over`` False: refuse, before any command or mission is sent, a vehicle that is
        armed (in the air, or in another flight's mission) with
        :class:`~companion.errors.NeedsOptionError`. ``shown_url``: the vehicle's own URL
        where ``url`` is the signing relay's loopback port, for the errors (None: ``url``)."""
        self.url = url
        self.shown_url = shown_url or url
        self.connect_timeout_s = connect_timeout_s
        self.take_over = take_over
        self.autopilot = Autopilot.OTHER
        self._stack = AsyncExitStack()
        self._system: object | None = None
        self._raw_offset = 0
        self.dropped_callbacks = 0
        """MAVSDK's count of dropped subscription callbacks at its last warning (0: none)."""
        self._drops: asyncio.Queue[int] = asyncio.Queue()
        self._positions = Fanout(self._subscribe_positions)

    async def __aenter__(self) -> MavsdkVehicle:
        log_subscribe(mavsdk_log.route)
        loop = asyncio.get_running_loop()

        def on_drops(so_far: int) -> None:  # on MAVSDK's thread
            self.dropped_callbacks = max(self.dropped_callbacks, so_far)
            loop.call_soon_threadsafe(self._drops.put_nowait, so_far)

        self._stack.callback(mavsdk_log.listen(on_drops))
        self._stack.push_async_callback(self._positions.close)
        self._stack.callback(sys.setswitchinterval, sys.getswitchinterval())
        sys.setswitchinterval(min(GIL_SWITCH_INTERVAL_S, sys.getswitchinterval()))
        config = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
        mavsdk = await self._stack.enter_async_context(Mavsdk(config))
        mavsdk_log.repeated_errors()  # this connection's errors only
        mavsdk_log.connecting(True)
        try:
            await mavsdk.add_any_connection(self.url)
            system = await mavsdk.first_autopilot(timeout_s=self.connect_timeout_s)
        except MavsdkError as e:
            mavsdk_log.connecting(False)
            await self._stack.aclose()
            raise VehicleError(f"cannot connect to {self.shown_url}: {e}") from e
        mavsdk_log.connecting(False)
        if system is None:
            await self._stack.aclose()
            said = mavsdk_log.repeated_errors()
            raise VehicleError(f"no autopilot answered on {self.shown_url} within "
                               f"{self.connect_timeout_s:g} s (check the URL and that it is "
                               f"running{'; MAVSDK: ' + said if said else ''})")
        self._system = system
        kind = str(getattr(await system.autopilot_type(), "name", "")).upper()
        self.autopilot = {"PX4": Autopilot.PX4, "ARDUPILOT": Autopilot.ARDUPILOT}.get(
            kind, Autopilot.OTHER)
        self.telemetry = TelemetryAsync(system)
        self.action = ActionAsync(system)
        self.mission = MissionAsync(system)
        self.mission_raw = MissionRawAsync(system)
        log.info("connected to %s autopilot on %s", self.autopilot.value, self.url)
        if not self.take_over:
            busy = await activity(self)
            if busy is not None:
                await self._stack.aclose()
                raise NeedsOptionError(
                    f"the vehicle on {self.shown_url} is {busy}: another flight may own it. No "
                    f"command or mission was sent; give --take-over to fly this survey "
                    f"instead")
        await self._request_streams()
        return self

    async def first_value(self, what: str, stream: AsyncIterator[object],
                          timeout_s: float = FIRST_VALUE_WAIT_S) -> object | None:
        """The first value of a telemetry stream within ``timeout_s`` (None if none came: the
        vehicle does not stream it unasked)."""
        try:
            async with asyncio.timeout(timeout_s):
                async for value in stream:
                    return value
        except TimeoutError:
            log.info("no %s from the vehicle within %g s", what, timeout_s)
        except MavsdkError as e:
            raise _refused(what, e) from e
        return None

    async def _request_streams(self) -> None:
        """Ask for the telemetry the flight reads (SET_MESSAGE_INTERVAL through MAVSDK's
        set_rate_*): ArduPilot streams nothing on a new link until asked, and MAVSDK asks only
        for a few, so health would never come good; PX4 streams fast on simulated time (about
        1,000 messages per wall second at 10x), so what is not read is lowered as well."""
        rates = dict(NEEDED_RATES_HZ)
        if self.autopilot is Autopilot.PX4:
            rates.update(dict.fromkeys(PX4_STREAMS_NOT_NEEDED, NOT_NEEDED_RATE_HZ))
        for name, hz in rates.items():
            setter = getattr(self.telemetry, f"set_rate_{name}")
            try:
                await self.call(f"set {name} rate", setter(hz))
            except VehicleError as e:  # MAVSDK answers UNSUPPORTED for some on ArduPilot
                level = logging.INFO if e.result == "UNSUPPORTED" else logging.WARNING
                log.log(level, "%s; that stream stays as the vehicle sends it", e)

    async def __aexit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                        tb: TracebackType | None) -> None:
        await self._stack.aclose()

    async def call(self, what: str, coro: object, timeout_s: float = COMMAND_TIMEOUT_S) -> object:
        """Await a MAVSDK call with a timeout, translating its errors."""
        try:
            async with asyncio.timeout(timeout_s):
                return await coro  # type: ignore[misc]
        except MavsdkError as e:
            raise _refused(what, e) from e
        except TimeoutError as e:
            raise VehicleError(f"{what} timed out after {timeout_s:g} s") from e

    async def wait_ready(self, timeout_s: float = READY_TIMEOUT_S,
                         awaiting: Callable[[str], None] | None = None) -> Home:
        """Wait for global position, home and armable; return home (never plan from lat = 0).
        ``awaiting`` is told what is still awaited each time that changes (a line for the
        operator); a timeout names what never came and the vehicle's last words."""
        missing = "the vehicle's health"
        since_s = time.monotonic()
        try:
            async with asyncio.timeout(timeout_s):
                async for health in self.telemetry.subscribe_health():
                    now_missing = ", ".join(name for ok, name in (
                        (health.is_global_position_ok, "global position"),
                        (health.is_home_position_ok, "home position"),
                        (health.is_armable, "armable")) if not ok)
                    if not now_missing:
                        break
                    if now_missing != missing and awaiting is not None:
                        awaiting(f"waiting for the vehicle: {now_missing} (up to "
                                 f"{timeout_s:g} s)")
                    missing = now_missing
                home = await self.telemetry.home()
        except TimeoutError as e:
            raise VehicleError(f"vehicle not ready within {timeout_s:g} s: no {missing}"
                               f"{its_words(since_s)}") from e
        if home.latitude_deg == 0 and home.longitude_deg == 0:
            raise VehicleError("vehicle reports home at lat = lon = 0: no real GPS fix yet")
        return Home(lat_deg=home.latitude_deg, lon_deg=home.longitude_deg,
                    alt_amsl_m=home.absolute_altitude_m)

    async def upload(self, waypoints: Sequence[Waypoint], home: Home, speed_m_s: float,
                     acceptance_radius_m: float) -> None:
        """Upload the survey and check it by downloading it back; a transfer that MAVSDK or the
        vehicle gives up on (a lossy link: TIMEOUT, or ArduPilot's TRANSFER_CANCELLED after 8 s
        without an item) is tried again, UPLOAD_ATTEMPTS times in all."""
        for attempt in range(1, UPLOAD_ATTEMPTS + 1):
            try:
                await self._upload_once(waypoints, home, speed_m_s, acceptance_radius_m)
                return
            except VehicleError as e:
                if not _RETRIED_TRANSFER.search(str(e)) or attempt == UPLOAD_ATTEMPTS:
                    raise
                log.warning("%s (attempt %d of %d); retrying", e, attempt, UPLOAD_ATTEMPTS)

    async def _upload_once(self, waypoints: Sequence[Waypoint], home: Home, speed_m_s: float,
                           acceptance_radius_m: float) -> None:
        if self.autopilot is Autopilot.ARDUPILOT:
            items = _raw_items(waypoints, home, acceptance_radius_m)
            self._raw_offset = 2
            await self.call("mission upload", self.mission_raw.upload_mission(items),
                             UPLOAD_TIMEOUT_S)
            back = await self.call("mission download", self.mission_raw.download_mission(),
                                    UPLOAD_TIMEOUT_S)
            got = [(i.x, i.y) for i in back if i.command == MAV_CMD_NAV_WAYPOINT][1:]  # type: ignore[attr-defined]
        else:
            await self.call("set RTL after mission",
                             self.mission.set_return_to_launch_after_mission(False))
            plan = MissionPlan([_mission_item(w, speed_m_s, acceptance_radius_m)
                                for w in waypoints])
            await self.call("mission upload", self.mission.upload_mission(plan), UPLOAD_TIMEOUT_S)
            back = await self.call("mission download", self.mission.download_mission(),
                                    UPLOAD_TIMEOUT_S)
            got = [(round(i.latitude_deg * 1e7), round(i.longitude_deg * 1e7))
                   for i in back.mission_items]  # type: ignore[attr-defined]
        want = [(round(w.lat_deg * 1e7), round(w.lon_deg * 1e7)) for w in waypoints]
        if got != want:
            raise VehicleError(f"mission verification failed: uploaded {len(want)} waypoints, "
                               f"the vehicle holds {len(got)} that differ")

    async def arm_and_start(self) -> None:
        """Arm, take off where the autopilot needs it, and start the mission, retrying the start
        while the vehicle refuses Mission mode (PX4 checks a new mission first) or stays on the
        ground after it."""
        await self.call("arm", self.action.arm())
        if self.autopilot is Autopilot.ARDUPILOT:
            await self.call("takeoff", self.action.takeoff())
        await start_mission(self, from_ground=True)

    async def replace_mission(self, waypoints: Sequence[Waypoint], home: Home, speed_m_s: float,
                              acceptance_radius_m: float) -> None:
        """In the air: hold, upload a new mission (verified as :meth:`upload` does) and fly it
        from its first waypoint.

        The hold comes first so the vehicle does not fly on toward the old mission's next item
        during the transfer (ArduPilot keeps executing the current command of a mission
        replaced in AUTO; QGroundControl pauses for the same reason). An upload resets the
        current item (PX4: to seq 0; ArduPilot: to seq 1, the takeoff item, which is skipped
        here by setting seq 2 current). Mission mode is then entered again, retried while PX4
        refuses it as it checks the new mission."""
        pause = (self.mission_raw.pause_mission if self.autopilot is Autopilot.ARDUPILOT
                 else self.mission.pause_mission)
        await self.call("mission pause", pause())
        await self.upload(waypoints, home, speed_m_s, acceptance_radius_m)
        if self.autopilot is Autopilot.ARDUPILOT:
            await self.call("set current mission item",
                             self.mission_raw.set_current_mission_item(self._raw_offset))
        await start_mission(self)

    def mission_plugin(self) -> MissionAsync | MissionRawAsync:
        """The plugin the mission is flown through (raw on ArduPilot, with home at seq 0)."""
        return self.mission_raw if self.autopilot is Autopilot.ARDUPILOT else self.mission

    async def take_off(self, alt_rel_m: float, timeout_s: float = COMMAND_TIMEOUT_S) -> None:
        """Arm and climb to ``alt_rel_m`` above home (guided control), waiting for the height."""
        await self.call("set takeoff altitude", self.action.set_takeoff_altitude(alt_rel_m))
        await self.call("arm", self.action.arm())
        await self.call("takeoff", self.action.takeoff())
        try:
            async with asyncio.timeout(timeout_s):
                async for p in self.positions():
                    if p.alt_rel_m >= 0.9 * alt_rel_m:
                        return
        except TimeoutError as e:
            raise VehicleError(f"takeoff did not reach {alt_rel_m:g} m within "
                               f"{timeout_s:g} s") from e

    async def goto(self, waypoint: Waypoint, home: Home) -> None:
        """Command the vehicle to fly to ``waypoint`` (guided control; yaw left free)."""
        await self.call("goto", self.action.goto_location(
            waypoint.lat_deg, waypoint.lon_deg, home.alt_amsl_m + waypoint.alt_rel_m, math.nan))

    async def return_to_launch(self) -> None:
        """Command RTL."""
        await self.call("return to launch", self.action.return_to_launch())

    def positions(self) -> AsyncIterator[Position]:
        """Position reports as they arrive, stamped on arrival. Every reader shares one MAVSDK
        subscription (:class:`~companion.flight.fanout.Fanout`): at a simulator's speed-up
        the position stream is most of MAVSDK's callbacks, and each reader of its own would
        add as many again."""
        return self._positions.subscribe()

    async def _subscribe_positions(self) -> AsyncIterator[Position]:
        async for p in self.telemetry.subscribe_position():
            yield Position(lat_deg=p.latitude_deg, lon_deg=p.longitude_deg,
                           alt_amsl_m=p.absolute_altitude_m, alt_rel_m=p.relative_altitude_m,
                           t_mono_s=time.monotonic())

    async def mission_states(self) -> AsyncIterator[MissionState]:
        """Survey progress, counted in survey waypoints (home and takeoff items excluded)."""
        async for p in self.mission_plugin().subscribe_mission_progress():
            total = p.total - self._raw_offset
            yield MissionState(reached=max(0, min(p.current - self._raw_offset, total)),
                               total=total)

    async def mission_over(self) -> bool:
        """Whether the mission is finished or at its last item, as MAVSDK holds it now (its
        own state, which dropped subscription callbacks do not touch): a MISSION_ITEM_REACHED
        lost on the link leaves ``is_mission_finished`` false for ever, with the last item
        current."""
        plugin = self.mission_plugin()
        if await self.call("mission finished", plugin.is_mission_finished()):
            return True
        progress = await self.call("mission progress", plugin.mission_progress())
        total, current = progress.total, progress.current  # type: ignore[attr-defined]
        return bool(total) and current >= total - 1

    async def dropped_callback_counts(self) -> AsyncIterator[int]:
        """MAVSDK's running count of dropped subscription callbacks, at each of its warnings."""
        while True:
            yield await self._drops.get()

    async def flight_modes(self) -> AsyncIterator[str]:
        """Flight mode names (MAVSDK's FlightMode)."""
        async for mode in self.telemetry.subscribe_flight_mode():
            yield str(mode.name)

    async def armed_states(self) -> AsyncIterator[bool]:
        """Armed (True) or disarmed."""
        async for armed in self.telemetry.subscribe_armed():
            yield bool(armed)

    async def landed_states(self) -> AsyncIterator[str]:
        """Landed state names (ON_GROUND, TAKING_OFF, IN_AIR, LANDING, UNKNOWN)."""
        async for state in self.telemetry.subscribe_landed_state():
            yield str(state.name)

    async def heading_deg(self) -> float:
        """The vehicle's heading now, degrees clockwise from true north (GLOBAL_POSITION_INT's
        ``hdg`` as MAVSDK last received it; NaN when the vehicle does not say). Read, not
        subscribed to: a subscription would add a callback to every position report, for a
        value the status logs a few times a second."""
        heading = await self.call("heading", self.telemetry.heading())
        return float(heading.heading_deg)  # type: ignore[attr-defined]

    async def battery_percentages(self) -> AsyncIterator[float]:
        """Remaining battery, percent (NaN when the vehicle does not say)."""
        async for battery in self.telemetry.subscribe_battery():
            yield float(battery.remaining_percent)


def _mission_item(w: Waypoint, speed_m_s: float, acceptance_radius_m: float) -> MissionItem:
    return MissionItem(
        latitude_deg=w.lat_deg, longitude_deg=w.lon_deg, relative_altitude_m=w.alt_rel_m,
        speed_m_s=speed_m_s, is_fly_through=True, gimbal_pitch_deg=math.nan,
        gimbal_yaw_deg=math.nan, camera_action=MissionItem.CameraAction.NONE,
        loiter_time_s=math.nan, camera_photo_interval_s=math.nan,
        acceptance_radius_m=acceptance_radius_m, yaw_deg=math.nan,
        camera_photo_distance_m=math.nan, vehicle_action=MissionItem.VehicleAction.NONE)


def _raw_items(waypoints: Sequence[Waypoint], home: Home,
               acceptance_radius_m: float) -> list[RawItem]:
    """Home (seq 0, AMSL), NAV_TAKEOFF (seq 1) to the first altitude, then the waypoints."""
    items = [RawItem(0, MAV_FRAME_GLOBAL, MAV_CMD_NAV_WAYPOINT, 1, 1, 0.0, 0.0, 0.0, 0.0,
                     round(home.lat_deg * 1e7), round(home.lon_deg * 1e7), home.alt_amsl_m, 0),
             RawItem(1, MAV_FRAME_GLOBAL_RELATIVE_ALT, MAV_CMD_NAV_TAKEOFF, 0, 1, 0.0, 0.0, 0.0,
                     math.nan, 0, 0, waypoints[0].alt_rel_m, 0)]
    for w in waypoints:
        items.append(RawItem(len(items), MAV_FRAME_GLOBAL_RELATIVE_ALT, MAV_CMD_NAV_WAYPOINT, 0,
                             1, 0.0, acceptance_radius_m, 0.0, math.nan,
                             round(w.lat_deg * 1e7), round(w.lon_deg * 1e7), w.alt_rel_m, 0))
    return items

