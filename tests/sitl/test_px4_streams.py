"""PX4's stream rates (``sitl_stub --stream-rates px4``, about 2,000 messages per wall second at
20x) and a companion that keeps up with them: it lowers what it does not read, sees MAVSDK drop
callbacks when something starves it, loses none through seconds of a busy event loop, flies
the survey without a drop, and ends the survey when the autopilot ends the mission, by its
progress or by holding with the mission finished."""

from __future__ import annotations

import asyncio
import collections
import sys
import time
from collections.abc import Coroutine
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink
from sitl_helpers import HOME, messages_within
from test_companion_fly import fly_stub, paper_mission

from companion.config import Mission
from companion.fieldlog import read_field_log
from companion.flight.control.mission import MissionControl
from companion.flight.runner import CONTROLS, radio_for
from companion.flight.stub_process import StubProcess
from companion.flight.vehicle import (
    GIL_SWITCH_INTERVAL_S,
    NEEDED_RATES_HZ,
    NOT_NEEDED_RATE_HZ,
    MavsdkVehicle,
)
from companion.simulate.job import experiments
from sitl_stub import PX4
from sitl_stub.telemetry import PX4_RATES_HZ, STREAM_RATES

pytestmark = pytest.mark.sitl

SPEEDUP = 20.0
COUNT_S = 4.0  # wall seconds of counting: 80 simulated seconds at 20x
RATE_TOLERANCE = 0.1


@pytest.mark.throughput
def test_px4_rates_stream_on_simulated_time(start_cli_stub) -> None:
    stub = start_cli_stub("--stream-rates", "px4", "--speedup", f"{SPEEDUP:g}")
    client = stub.client
    client.recv(mavlink.MAVLink_global_position_int_message, timeout_s=5.0)  # GPS has a fix
    counts = collections.Counter(msg.get_msgId() for msg in messages_within(
        client.sock, client.mav, COUNT_S))
    for msg_id, rate_hz in PX4_RATES_HZ.items():
        expected = rate_hz * SPEEDUP * COUNT_S
        name = mavlink.mavlink_map[msg_id].msgname
        assert abs(counts[msg_id] - expected) <= RATE_TOLERANCE * expected + 2, (name, counts)
    total = sum(counts.values()) / COUNT_S
    assert total > 0.9 * sum(PX4_RATES_HZ.values()) * SPEEDUP  # no wall cap: ~2,000 per s


async def test_the_companion_lowers_what_it_does_not_read(start_stub, port) -> None:
    stub = await start_stub(port, profile=PX4, speedup=SPEEDUP, streams=STREAM_RATES["px4"])
    async with MavsdkVehicle(f"udpin://127.0.0.1:{port}"):
        telemetry = stub.vehicle.telemetry

        def rate_hz(msg_id: int) -> float:
            return 1e6 / telemetry.interval_us(msg_id)

        assert rate_hz(mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT) == NEEDED_RATES_HZ["position"]
        assert rate_hz(mavlink.MAVLINK_MSG_ID_SYS_STATUS) == NEEDED_RATES_HZ["health"]
        for msg_id in (mavlink.MAVLINK_MSG_ID_ATTITUDE, mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION,
                       mavlink.MAVLINK_MSG_ID_HIGHRES_IMU, mavlink.MAVLINK_MSG_ID_ODOMETRY,
                       mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, mavlink.MAVLINK_MSG_ID_ALTITUDE):
            assert rate_hz(msg_id) == NOT_NEEDED_RATE_HZ
        # MAVSDK uses TIMESYNC itself and has no setter for it: left at PX4's rate
        tsync = mavlink.MAVLINK_MSG_ID_TIMESYNC
        assert rate_hz(tsync) == PX4_RATES_HZ[tsync]


async def test_dropped_callbacks_are_seen_when_telemetry_is_starved() -> None:
    # MAVSDK hands telemetry to Python on its own thread; a Python thread that keeps the GIL
    # (as pure-Python estimator work would) starves it until its queue overflows
    with StubProcess(HOME.lat_deg, HOME.lon_deg, HOME.alt_amsl_m, speedup=50,
                     extra_args=("--stream-rates", "px4")) as process:
        async with MavsdkVehicle(process.url) as vehicle:
            await vehicle.wait_ready()
            counts = vehicle.dropped_callback_counts()
            positions = vehicle.positions()
            await anext(positions)
            switch_s = sys.getswitchinterval()
            sys.setswitchinterval(2.0)
            try:
                busy_until = time.monotonic() + 2.0
                while time.monotonic() < busy_until:
                    pass
            finally:
                sys.setswitchinterval(switch_s)
            async with asyncio.timeout(10):
                so_far = await anext(counts)
            await positions.aclose()
    assert so_far >= 1
    assert vehicle.dropped_callbacks >= so_far


async def test_a_busy_event_loop_starves_no_telemetry() -> None:
    # the flight's readers (two of the position track, the heading poll) while the event
    # loop's thread runs pure Python for seconds at a time, as a slow estimator update would:
    # MAVSDK's callbacks still reach Python, one position subscription and a 1 ms GIL switch
    # interval between them (at Python's 5 ms, 3 s bursts were seen to drop hundreds)
    switch_s = sys.getswitchinterval()
    with StubProcess(HOME.lat_deg, HOME.lon_deg, HOME.alt_amsl_m, speedup=SPEEDUP,
                     extra_args=("--stream-rates", "px4")) as process:
        async with MavsdkVehicle(process.url) as vehicle:
            assert sys.getswitchinterval() == GIL_SWITCH_INTERVAL_S
            await vehicle.wait_ready()
            received = [0, 0]

            async def follow(index: int) -> None:
                async for _ in vehicle.positions():
                    received[index] += 1

            async def poll_headings() -> None:
                while True:
                    await vehicle.heading_deg()
                    await asyncio.sleep(0.1)

            readers = [asyncio.create_task(follow(0)), asyncio.create_task(follow(1)),
                       asyncio.create_task(poll_headings())]
            await asyncio.sleep(1.0)
            for _ in range(3):
                busy_until = time.monotonic() + 2.5
                while time.monotonic() < busy_until:
                    pass
                await asyncio.sleep(0.5)
            for task in readers:
                task.cancel()
            await asyncio.wait(readers)
    assert sys.getswitchinterval() == switch_s  # given back when the vehicle closes
    assert vehicle.dropped_callbacks == 0
    # both readers saw every position: 10 Hz of vehicle time for about 10 s at 20x
    assert received[0] == received[1]
    assert received[0] >= 0.8 * NEEDED_RATES_HZ["position"] * SPEEDUP * 9.0


async def test_fly_at_px4_rates_measures_every_waypoint_without_drops(tmp_path: Path) -> None:
    mission = paper_mission()
    log_path = tmp_path / "flight.jsonl"
    summary = await fly_stub(mission, log_path, stub={
        "speedup": SPEEDUP, "extra_args": ("--stream-rates", "px4")})
    log = read_field_log(log_path)
    names = [e.name for e in log.events]
    assert [m.waypoint_index for m in log.measurements] == list(range(121))
    assert "callbacks_dropped" not in names
    assert summary.dropped_callbacks == 0
    assert summary.missed == 0
    assert summary.measurements == 121
    # the autopilot's end comes at most once: PX4 tells progress up to a second late, so the
    # last waypoint may be reached by position and the survey end before it says so
    assert len([e for e in log.events if e.name == "mission_ended"]) <= 1
    assert names[-3:] == ["survey_complete", "result", "return_to_launch"]


class HangsNearTheEnd:
    """The simulated radio, except that it never answers near the last ``count`` waypoints."""

    knows_truth = True

    def __init__(self, mission: Mission, count: int) -> None:
        self._inner = radio_for(mission)
        planned = experiments(mission, ("CUM",))["fixed"].waypoints_enu_m
        self._silent_enu_m = planned[-count:, :2]
        self._radius_m = 2.0 * mission.flight.acceptance_radius_m

    async def read(self, position_enu_m, samples, dwell_s):  # type: ignore[no-untyped-def]
        gaps = np.hypot(*(self._silent_enu_m - np.asarray(position_enu_m[:2])).T)
        if np.min(gaps) <= self._radius_m:
            await asyncio.Event().wait()  # never answers: the read timeout ends it
        return await self._inner.read(position_enu_m, samples, dwell_s)

    async def close(self) -> None:
        await self._inner.close()


async def test_the_mission_end_ends_the_survey_and_reports_what_is_unmeasured(
        tmp_path: Path) -> None:
    silent = 8
    # four tracks of the paper's (44 waypoints): the end is what is tested, not the survey
    mission = paper_mission(**{"radio.read_timeout_s": 1.0, "survey.height_m": 90.0,
                               "radio.simulated_target_enu_m": (150.0, 45.0, 0.0)})
    waypoints = len(experiments(mission, ("CUM",))["fixed"].waypoints_enu_m)
    log_path = tmp_path / "flight.jsonl"
    summary = await fly_stub(mission, log_path, radio=HangsNearTheEnd(mission, silent), stub={
        "speedup": SPEEDUP, "extra_args": ("--stream-rates", "px4")})
    log = read_field_log(log_path)

    def at(name: str) -> float:
        return next(e.t_mono_s for e in log.events if e.name == name)

    hold = next(e.t_mono_s for e in log.events
                if e.name == "flight_mode" and e.detail["value"] == "HOLD")
    end = min(hold, at("mission_ended"))
    # without the end, each silent waypoint would cost its own read timeout (8 s in all); with
    # it, at most the reading in progress at the end and one after it
    assert at("survey_complete") - end <= 2 * mission.radio.read_timeout_s + 1.0
    missed = {e.detail["waypoint_index"] for e in log.events if e.name == "waypoint_missed"}
    timed_out = {e.detail["waypoint_index"] for e in log.events if e.name == "radio_timeout"}
    measured = {m.waypoint_index for m in log.measurements}
    assert missed
    assert timed_out
    assert all(e.detail["reason"] == "mission_ended" for e in log.events
               if e.name == "waypoint_missed")
    assert missed | timed_out == set(range(waypoints - silent, waypoints))
    assert measured == set(range(waypoints - silent))
    assert summary.missed == len(missed)
    assert summary.measurements == waypoints - silent


class ProgressLost(MissionControl):
    """Mission control with every mission-progress report lost (as MAVSDK loses them when it
    drops callbacks: a progress update is sent once, on change): arrivals only from positions."""

    def tasks(self) -> list[Coroutine[Any, Any, None]]:
        return [self.arrivals_by_position(), self.end_on_hold()]


async def test_hold_after_the_mission_ends_the_survey_when_progress_is_lost(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(CONTROLS, "mission", ProgressLost)
    mission = paper_mission()
    log_path = tmp_path / "flight.jsonl"
    # the link is down over the last waypoints (simulated s; the mission ends near 490 s): no
    # position of them reaches the track, and the vehicle holds at the last one
    summary = await fly_stub(mission, log_path, stub={
        "speedup": SPEEDUP, "extra_args": ("--stream-rates", "px4", "--outage", "440,120")})
    log = read_field_log(log_path)
    hold = next(e.t_mono_s for e in log.events
                if e.name == "flight_mode" and e.detail["value"] == "HOLD")
    ended = [e for e in log.events if e.name == "mission_ended"]
    assert [e.detail["source"] for e in ended] == ["hold"]
    survey_complete = next(e.t_mono_s for e in log.events if e.name == "survey_complete")
    assert survey_complete - hold <= 2.0  # not the mission timeout (180 s)
    missed = [e.detail["waypoint_index"] for e in log.events if e.name == "waypoint_missed"]
    assert missed
    assert summary.missed == len(missed)
    assert summary.measurements + len(missed) == 121
    assert {m.waypoint_index for m in log.measurements} == set(range(121)) - set(missed)
