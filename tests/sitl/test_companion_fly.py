"""`companion fly` end to end: the real MAVSDK library flying sitl_stub (a child process) over
loopback UDP, with the simulated radio, writing a real field log."""

from __future__ import annotations

import asyncio
from pathlib import Path

import numpy as np
import pytest

from companion.config import Mission, load_mission, with_overrides
from companion.errors import ConfigError, VehicleError
from companion.fieldlog import read_field_log
from companion.flight.localizer import LiveLocalizer
from companion.flight.options import FlightOptions
from companion.flight.runner import fly, radio_for
from companion.flight.stub_process import StubProcess
from companion.flight.summary import FlightSummary
from companion.localization import REFERENCES, STRATEGIES, History, Tracker, make_strategy
from companion.radio import RadioReading
from companion.simulate.job import experiments
from companion.simulate.monte_carlo import draw_ranges_m

pytestmark = pytest.mark.sitl

REPO = Path(__file__).resolve().parents[2]


def paper_mission(**overrides: object) -> Mission:
    base = load_mission(REPO / "missions" / "paper.yaml")
    return with_overrides(
        base, {"radio.shadowing_sigma_db": 2.0, "simulation.seed": 7, **overrides}
    )


def stub_for(mission: Mission, **kwargs: object) -> StubProcess:
    o = mission.origin
    return StubProcess(o.lat_deg, o.lon_deg, o.alt_m, **kwargs)  # type: ignore[arg-type]


async def fly_stub(mission: Mission, log_path: Path, *, stub: dict | None = None,
                   home: tuple[float, float, float] | None = None, console=lambda _: None,
                   radio=None, **options: object) -> FlightSummary:
    """Fly ``mission`` against a sitl_stub child process at ``home`` (default: the mission
    origin; ``stub``: its keyword arguments); ``options`` override the FlightOptions (CUM/DRL,
    180 s by default)."""
    settings = {"strategy": "CUM", "reference": "DRL", "mission_timeout_s": 180.0, **options}
    stub_args = {"speedup": 50, **(stub or {})}
    process = StubProcess(*home, **stub_args) if home else stub_for(mission, **stub_args)
    with process:
        return await fly(mission, FlightOptions(url=process.url, log_path=log_path,
                                                **settings), console, radio)


def predicted_threshold_waypoint(mission: Mission) -> int | None:
    """The waypoint where `companion simulate`'s trial 0 (same seed and noise stream) first
    brings CUM/DRL below theta at the fixed target."""
    spec = experiments(mission, ("CUM",), ("DRL",))["fixed"]
    ranges = draw_ranges_m(spec, 0)[0]
    truth = spec.targets_enu_m[0]
    tracker = Tracker(make_strategy("CUM"), "DRL", mission.localization.solver(mission.survey),
                      (), truth[2])
    for n in range(1, len(ranges) + 1):
        step = tracker.update(History(spec.waypoints_enu_m[:n], ranges[:n]))
        if np.linalg.norm(step.estimate_enu_m - truth) < mission.localization.threshold_m:
            return n - 1
    return None


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
async def test_fly_the_paper_survey(tmp_path: Path, autopilot: str) -> None:
    mission = paper_mission()
    lines: list[str] = []
    log_path = tmp_path / "flight.jsonl"
    # ArduPilot streams nothing until asked (--quiet-streams): the companion must ask
    quiet = ("--quiet-streams",) if autopilot == "ardupilot" else ()
    summary = await fly_stub(mission, log_path, console=lines.append,
                             stub={"speedup": 40, "autopilot": autopilot, "extra_args": quiet})
    log = read_field_log(log_path)
    assert log.damaged_lines == 0
    assert log.header["autopilot"] == autopilot
    # one measurement per waypoint, in order, taken where the waypoint is
    assert [m.waypoint_index for m in log.measurements] == list(range(121))
    planned = experiments(mission, ("CUM",))["fixed"].waypoints_enu_m
    for m in log.measurements:
        offset = np.hypot(
            m.east_m - planned[m.waypoint_index, 0], m.north_m - planned[m.waypoint_index, 1]
        )
        assert offset <= mission.flight.acceptance_radius_m + 1.0
    # every strategy x reference estimates after every measurement, the primary first
    assert len(log.estimates) == 121 * len(STRATEGIES) * len(REFERENCES)
    assert all(e.primary == ((e.strategy, e.reference) == ("CUM", "DRL")) for e in log.estimates)
    names = [e.name for e in log.events]
    assert names[:3] == ["connected", "uploaded", "mission_started"]
    assert names[-3:] == ["survey_complete", "result", "return_to_launch"]
    # the threshold event is where simulate predicts it for the same seed and noise stream
    threshold = [e for e in log.events if e.name == "threshold_reached"]
    assert len(threshold) == 1
    assert threshold[0].detail["waypoint_index"] == predicted_threshold_waypoint(mission)
    assert summary.measurements == 121
    # the steps before the first waypoint, then one line per waypoint (and, while the vehicle
    # boots, what is awaited)
    lines = [line for line in lines if not line.startswith("waiting for the vehicle: ")]
    assert lines[0].startswith("connecting to ")
    assert lines[1] == f"autopilot found: {autopilot} on {lines[0].split()[2]}"
    assert lines[2:4] == ["mission uploaded and verified: 121 waypoints",
                          "armed; taking off and flying the survey"]
    assert len(lines) == 4 + 121
    assert lines[-1].startswith("wp  121/121")


async def test_logged_estimates_replay_exactly(tmp_path: Path) -> None:
    mission = paper_mission()
    log_path = tmp_path / "flight.jsonl"
    await fly_stub(mission, log_path, strategy="CHLM", reference="SRL")
    log = read_field_log(log_path)
    replay = LiveLocalizer(
        tuple(STRATEGIES),
        REFERENCES,
        ("CHLM", "SRL"),
        mission.localization.solver(mission.survey),
        mission.localization.target_up_m,
    )
    by_measurement: dict[int, list] = {}
    for e in log.estimates:
        by_measurement.setdefault(e.measurement_index, []).append(e)
    for i, m in enumerate(log.measurements):
        again = replay.add((m.east_m, m.north_m, m.up_m), m.range_m)
        for logged, live in zip(by_measurement[i], again, strict=True):
            assert (logged.strategy, logged.reference) == (live.strategy, live.reference)
            if logged.east_m is None:
                assert not np.isfinite(live.step.estimate_enu_m).all()
            else:
                np.testing.assert_allclose(
                    [logged.east_m, logged.north_m], live.step.estimate_enu_m[:2], atol=1e-9
                )


async def test_mission_outside_geofence_is_refused_before_upload(tmp_path: Path) -> None:
    mission = paper_mission(**{"flight.max_distance_from_home_m": 200.0})
    log_path = tmp_path / "flight.jsonl"
    with pytest.raises(ConfigError, match=r"flight\.max_distance_from_home_m: the survey "
                                          r"reaches 424 m from home"):
        await fly_stub(mission, log_path, stub={"speedup": 20})
    assert not log_path.exists()


class FlakyRadio:
    """A third-party-like driver around the simulated one that fails in every way a receiver
    can: every 5th read raises, every 7th returns NaN, every 11th is saturated and every 13th
    hangs past the read timeout."""

    knows_truth = True

    def __init__(self, mission: Mission) -> None:
        self._inner = radio_for(mission)
        self.reads = 0

    async def read(self, position_enu_m, samples, dwell_s):  # type: ignore[no-untyped-def]
        self.reads += 1
        reading = await self._inner.read(position_enu_m, samples, dwell_s)
        if self.reads % 5 == 0:
            raise OSError("USB transfer failed")
        if self.reads % 7 == 0:
            return RadioReading(rssi_dbm=float("nan"), samples=samples)
        if self.reads % 11 == 0:
            return RadioReading(rssi_dbm=-20.0, samples=samples, saturated=True)
        if self.reads % 13 == 0:
            await asyncio.sleep(5.0)
        return reading

    async def close(self) -> None:
        await self._inner.close()


def _every(k: int, exclude: tuple[int, ...] = ()) -> set[int]:
    """Waypoint indices whose (1-based) read number is a multiple of k and of none before."""
    return {i for i in range(121) if (i + 1) % k == 0 and all((i + 1) % e for e in exclude)}


async def test_a_failing_radio_loses_only_its_readings(tmp_path: Path) -> None:
    mission = paper_mission(**{"radio.read_timeout_s": 0.3})
    log_path = tmp_path / "flight.jsonl"
    summary = await fly_stub(mission, log_path, radio=FlakyRadio(mission))
    log = read_field_log(log_path)

    def waypoints(name: str) -> set[int]:
        return {e.detail["waypoint_index"] for e in log.events if e.name == name}

    # a measurement loop behind the vehicle at the mission's end (a loaded machine) reads on
    # until a reading times out after the end; the waypoints after it are reported unread
    unread = {e.detail["waypoint_index"] for e in log.events
              if e.name == "waypoint_missed" and e.detail.get("reason") == "mission_ended"}
    assert unread == set(range(121 - len(unread), 121))
    if unread:
        assert max(waypoints("radio_timeout")) < min(unread)
    read = set(range(121)) - unread
    errors = [e for e in log.events if e.name == "radio_error"]
    assert all("OSError: USB transfer failed" in e.detail["error"] for e in errors)
    assert waypoints("radio_error") == _every(5) & read
    no_reading = [e for e in log.events if e.name == "no_reading"]
    assert {e.detail["waypoint_index"] for e in no_reading if not e.detail["saturated"]} == (
        _every(7, (5,)) & read)
    assert {e.detail["waypoint_index"] for e in no_reading if e.detail["saturated"]} == (
        _every(11, (5, 7)) & read)
    assert waypoints("radio_timeout") == _every(13, (5, 7, 11)) & read
    lost = waypoints("radio_error") | waypoints("no_reading") | waypoints("radio_timeout")
    assert [m.waypoint_index for m in log.measurements] == [i for i in sorted(read)
                                                            if i not in lost]
    assert summary.measurements == 121 - len(lost) - len(unread)
    assert log.events[-1].name == "return_to_launch"


async def test_packet_loss_and_an_outage_lose_no_measurement_taken(tmp_path: Path) -> None:
    # four tracks of the paper's (44 waypoints): the upload and its check are most of the time,
    # each lost item waiting for MAVSDK's 0.5 s retry (the whole survey took 70 s, this 25 s)
    mission = paper_mission(**{"survey.height_m": 90.0,
                               "radio.simulated_target_enu_m": (150.0, 45.0, 0.0)})
    waypoints = len(experiments(mission, ("CUM",))["fixed"].waypoints_enu_m)
    log_path = tmp_path / "flight.jsonl"
    # 10 % loss each way, and a 5 s outage (vehicle time) in the survey: the upload under loss
    # takes about 17 s of wall time (340 s of the stub's at 20x), the survey 180 s after it
    faults = ("--loss-pct", "10", "--outage", "450,5", "--seed", "3")
    await fly_stub(mission, log_path, stub={"speedup": 20, "extra_args": faults},
                   mission_timeout_s=240.0)
    log = read_field_log(log_path)
    assert log.damaged_lines == 0
    measured = [m.waypoint_index for m in log.measurements]
    missed = [e.detail["waypoint_index"] for e in log.events if e.name == "waypoint_missed"]
    assert sorted(measured + missed) == list(range(waypoints))  # every waypoint accounted for
    assert len(measured) >= waypoints - 3
    assert len(log.estimates) == len(measured) * len(STRATEGIES) * len(REFERENCES)
    assert [e.name for e in log.events][-3:] == ["survey_complete", "result", "return_to_launch"]


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
async def test_guided_control_flies_gotos(tmp_path: Path, autopilot: str) -> None:
    # a smaller survey: guided control stops at every waypoint
    mission = paper_mission(**{"survey.width_m": 90.0, "survey.height_m": 60.0,
                               "radio.simulated_target_enu_m": (40.0, 25.0, 0.0)})
    log_path = tmp_path / "flight.jsonl"
    summary = await fly_stub(mission, log_path, stub={"autopilot": autopilot},
                             control="guided", mission_timeout_s=120.0)
    log = read_field_log(log_path)
    assert log.header["control"] == "guided"
    names = [e.name for e in log.events]
    assert "uploaded" not in names  # guided control sends no mission
    assert names[0] == "connected"
    assert "took_off" in names
    modes = [e.detail["value"] for e in log.events if e.name == "flight_mode"]
    assert "MISSION" not in modes  # guided control never enters mission mode
    assert [m.waypoint_index for m in log.measurements] == list(range(12))
    planned = experiments(mission, ("CUM",))["fixed"].waypoints_enu_m
    for m in log.measurements:
        assert np.hypot(m.east_m - planned[m.waypoint_index, 0],
                        m.north_m - planned[m.waypoint_index, 1]) <= 2.0
        assert abs(m.up_m - 20.0) < 2.0
    assert summary.measurements == 12


class RealLikeRadio(FlakyRadio):
    """The simulated channel behind a driver that, like a real receiver, knows no truth."""

    knows_truth = False

    async def read(self, position_enu_m, samples, dwell_s):  # type: ignore[no-untyped-def]
        return await self._inner.read(position_enu_m, samples, dwell_s)


async def test_without_truth_the_threshold_uses_the_predicted_error(tmp_path: Path) -> None:
    mission = paper_mission()
    log_path = tmp_path / "flight.jsonl"
    await fly_stub(mission, log_path, radio=RealLikeRadio(mission))
    log = read_field_log(log_path)
    assert all(m.true_range_m is None for m in log.measurements)
    assert all(e.true_error_m is None for e in log.estimates)
    primary = [e for e in log.estimates if e.primary and e.ok]
    assert primary
    assert all(e.predicted_error_m is not None and e.predicted_error_m > 0 for e in primary)
    (threshold,) = [e for e in log.events if e.name == "threshold_reached"]
    assert threshold.detail["source"] == "predicted"
    assert threshold.detail["error_m"] < mission.localization.threshold_m


async def test_origin_at_home_with_an_offset(tmp_path: Path) -> None:
    # SITL starts somewhere else (Zurich); the survey is centred on wherever home is
    mission = paper_mission(**{"origin": {"home": True, "offset_east_m": -45.0,
                                          "offset_north_m": -30.0},
                               "survey.width_m": 90.0, "survey.height_m": 60.0,
                               "radio.simulated_target_enu_m": (40.0, 25.0, 0.0)})
    log_path = tmp_path / "flight.jsonl"
    await fly_stub(mission, log_path, home=(47.3977, 8.5456, 488.0))
    log = read_field_log(log_path)
    assert log.header["home"]["lat_deg"] == pytest.approx(47.3977, abs=1e-6)
    first, last = log.measurements[0], log.measurements[-1]
    # waypoint 0 is 45 m west and 30 m south of home; the last, 45 m east and 30 m north
    assert (first.east_m, first.north_m) == (pytest.approx(0.0, abs=2.5), pytest.approx(0.0,
                                                                                       abs=2.5))
    assert (last.east_m, last.north_m) == (pytest.approx(90.0, abs=2.5), pytest.approx(60.0,
                                                                                      abs=2.5))
    assert first.lat_deg < 47.3977 < last.lat_deg
    assert len(log.measurements) == 12


async def test_a_long_outage_is_logged_and_the_survey_completes(tmp_path: Path) -> None:
    mission = paper_mission()
    log_path = tmp_path / "flight.jsonl"
    # 80 s of vehicle time without a link at 20x: 4 s of wall time, past the 3 s link timeout;
    # duplicated packets on top
    faults = ("--outage", "120,80", "--duplicate-pct", "5", "--seed", "4")
    await fly_stub(mission, log_path, stub={"speedup": 20, "extra_args": faults})
    log = read_field_log(log_path)
    names = [e.name for e in log.events]
    assert "link_lost" in names
    assert names.index("link_regained") > names.index("link_lost")
    measured = [m.waypoint_index for m in log.measurements]
    missed = [e.detail["waypoint_index"] for e in log.events if e.name == "waypoint_missed"]
    assert missed  # the vehicle flew on while we were blind
    assert sorted(measured + missed) == list(range(121))
    assert len(set(measured)) == len(measured)  # duplicates did not double a measurement
    assert names[-3:] == ["survey_complete", "result", "return_to_launch"]


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        ({"flight.altitude_m": 150.0}, r"flight\.altitude_m: 150 m is above the 120 m limit"),
        ({"survey.waypoint_spacing_m": 3.0, "survey.track_spacing_m": 3.0,
          "flight.max_distance_from_home_m": 5000.0},
         r"survey: 10201 waypoints exceed flight\.max_waypoints = 1000"),
    ],
)
async def test_unsafe_plans_are_refused_before_upload(tmp_path: Path, overrides: dict,
                                                      message: str) -> None:
    log_path = tmp_path / "flight.jsonl"
    with pytest.raises(ConfigError, match=message):
        await fly_stub(paper_mission(**overrides), log_path, stub={"speedup": 20})
    assert not log_path.exists()


async def test_a_survey_past_its_timeout_is_one_vehicle_error(tmp_path: Path) -> None:
    log_path = tmp_path / "flight.jsonl"
    with pytest.raises(VehicleError, match=r"the survey did not finish within 2 s"):
        await fly_stub(paper_mission(), log_path, stub={"speedup": 5}, mission_timeout_s=2.0)
    log = read_field_log(log_path)
    assert log.events[-1].name == "error"
    assert log.damaged_lines == 0
