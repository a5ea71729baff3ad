"""`companion fly --search active` against sitl_stub through the real MAVSDK library: the
re-plan mid-flight (mission upload in the air on PX4 and ArduPilot, gotos in guided control),
the fallback when the emitter moves, and `companion analyze` on the log."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from sitl_helpers import records_before
from test_companion_fly import fly_stub, paper_mission

from companion.analysis.pipeline import analyze_logs
from companion.config import Mission, with_overrides
from companion.errors import ConfigError
from companion.fieldlog import FieldLog, read_field_log
from companion.flight.options import FlightOptions
from companion.flight.runner import fly, radio_for
from companion.flight.summary import format_flight_summary
from companion.flight.waypoints import to_waypoints
from companion.geo import GeoOrigin
from companion.localization.area import AreaBox
from companion.mission import area_corners_enu_m, parallel_track_enu_m
from companion.radio import RadioReading

pytestmark = pytest.mark.sitl

LAWNMOWER = 121
PATTERN = 10  # 2 legs x search.leg_points (5)


def active_mission(**overrides: object) -> Mission:
    # short patterns keep the flights quick; the trigger as the tests were written
    return paper_mission(**{"search.mode": "active", "search.leg_points": 5,
                            "search.trigger_error_m": 30.0, **overrides})


LOST = ("waypoint_missed", "no_position", "radio_timeout", "radio_error", "no_reading")
"""Events of a waypoint reached without a measurement (under CPU load a telemetry gap can
lose a waypoint's positions): each planned waypoint is either measured or one of these."""


def flown_sequence(log_path: Path) -> list[int]:
    """Waypoint indices in the order the flight dealt with them (the field log's line order):
    measured, or reported lost."""
    order = []
    for line in log_path.read_text().splitlines():
        record = json.loads(line)
        if record["kind"] == "measurement":
            order.append(record["waypoint_index"])
        elif record["kind"] == "event" and record["name"] in LOST:
            order.append(record["detail"]["waypoint_index"])
    return order


def measured_before(log_path: Path, event: str) -> list[int]:
    """Waypoint indices dealt with (as :func:`flown_sequence`) before the first ``event`` in
    the field log's line order."""
    return [r["waypoint_index"] if r["kind"] == "measurement" else r["detail"]["waypoint_index"]
            for r in records_before(log_path, event)
            if r["kind"] == "measurement" or (r["kind"] == "event" and r["name"] in LOST)]


def planned_points(log: FieldLog, mission: Mission) -> dict[int, np.ndarray]:
    """The planned (east, north) of every waypoint index, lawnmower and pattern."""
    lawnmower = parallel_track_enu_m(mission.survey.area(), mission.flight.altitude_m)
    replan = next(e for e in log.events if e.name == "search_replanned")
    points = {i: lawnmower[i, :2] for i in range(LAWNMOWER)}
    first = replan.detail["first_waypoint_index"]
    for k, p in enumerate(replan.detail["waypoints_enu_m"]):
        points[first + k] = np.array(p[:2])
    return points


def check_distances(log: FieldLog, mission: Mission, sequence: list[int]) -> None:
    """Each measurement's flight distance is the planned path along ``sequence`` to it."""
    points = planned_points(log, mission)
    path = np.array([points[i] for i in sequence])
    along = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(path, axis=0).T))])
    expected = dict(zip(sequence, along, strict=True))
    for m in log.measurements:
        assert m.flight_distance_m == pytest.approx(expected[m.waypoint_index], abs=1e-6)
        gap = np.hypot(m.east_m - points[m.waypoint_index][0],
                       m.north_m - points[m.waypoint_index][1])
        assert gap <= mission.flight.acceptance_radius_m + 1.0


def check_active_log(log_path: Path, mission: Mission) -> dict:
    """What every completed active flight must show; returns the re-plan's detail."""
    log = read_field_log(log_path)
    assert log.damaged_lines == 0
    replans = [e for e in log.events if e.name == "search_replanned"]
    assert len(replans) == 1
    detail = replans[0].detail
    trigger = detail["waypoint_index"]
    assert detail["radius95_m"] < detail["trigger_error_m"] == 30.0  # the trigger reads the radius
    assert detail["first_waypoint_index"] == LAWNMOWER
    # inside the survey area, WGS84 matching ENU
    area = AreaBox.from_corners(area_corners_enu_m(mission.survey.area()))
    enu = np.array(detail["waypoints_enu_m"])
    assert enu.shape == (PATTERN, 3)
    assert np.all(area.contains(enu, margin_m=1e-6))
    # the WGS84 logged is what mission control uploads and guided control flies to
    sent = to_waypoints(enu, GeoOrigin(**log.header["origin"]), mission.flight.altitude_m)
    np.testing.assert_allclose(np.array(detail["waypoints_wgs84"]),
                               [[w.lat_deg, w.lon_deg, w.alt_rel_m] for w in sent], atol=1e-9)
    # the lawnmower to the trigger (and on to the last waypoint passed while the estimators
    # were deciding), then the pattern: every waypoint measured or reported lost
    sequence = flown_sequence(log_path)
    flown = detail["last_flown_waypoint_index"]
    assert flown >= trigger
    expected = [*range(flown + 1), *range(LAWNMOWER, LAWNMOWER + PATTERN)]
    assert sequence[: len(expected)] == expected
    assert measured_before(log_path, "search_replanned") == list(range(flown + 1))
    assert detail["measurement_index"] == [m.waypoint_index for m in log.measurements].index(
        trigger)
    check_distances(log, mission, sequence)
    trigger_distance = next(m.flight_distance_m for m in log.measurements
                            if m.waypoint_index == trigger)
    assert detail["flight_distance_m"] == pytest.approx(trigger_distance)
    return detail


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
async def test_active_search_in_mission_control(tmp_path: Path, autopilot: str) -> None:
    mission = active_mission()
    lines: list[str] = []
    log_path = tmp_path / "flight.jsonl"
    # PX4 refuses Mission mode for 2 s after each upload while it checks the mission;
    # ArduPilot streams nothing until asked
    extra = ("--mission-check-s", "2") if autopilot == "px4" else ("--quiet-streams",)
    summary = await fly_stub(mission, log_path, console=lines.append,
                             stub={"autopilot": autopilot, "extra_args": extra})
    log = read_field_log(log_path)
    detail = check_active_log(log_path, mission)
    flown = detail["last_flown_waypoint_index"]
    # the pattern finishes the search: no lawnmower waypoint after the last one passed before
    # it is measured
    assert len(flown_sequence(log_path)) == flown + 1 + PATTERN < LAWNMOWER
    assert summary.measurements == len(log.measurements)
    # the summary counts what the search meant to fly: the skipped lawnmower is not missing
    assert summary.skipped_waypoints == LAWNMOWER - (flown + 1)
    assert (f"measurements: {summary.measurements} of {flown + 1 + PATTERN} waypoints "
            f"({LAWNMOWER - flown - 1} lawnmower waypoints skipped by the active search)"
            ) in format_flight_summary(summary)
    lawnmower = parallel_track_enu_m(mission.survey.area(), mission.flight.altitude_m)
    full_length = float(np.sum(np.hypot(*np.diff(lawnmower[:, :2], axis=0).T)))
    assert log.measurements[-1].flight_distance_m < full_length / 2
    names = [e.name for e in log.events]
    assert names.count("uploaded") == 2
    assert names.count("mission_started") == 2
    assert names[-3:] == ["survey_complete", "result", "return_to_launch"]
    assert log.events[-3].detail["search"] == "pattern"
    assert "search_fallback" not in names
    # near the simulated target at the end
    final = next(e for e in reversed(log.estimates) if e.primary)
    assert final.true_error_m < mission.localization.threshold_m
    # the console: one line for the re-plan, numbering on past the lawnmower
    assert sum(line.startswith("search: re-planned") for line in lines) == 1
    assert lines[-1].startswith(f"wp  {LAWNMOWER + PATTERN}/{LAWNMOWER + PATTERN}")
    if autopilot == "px4":
        # companion analyze reads it: every measurement, pattern included, replayed
        result = analyze_logs([log_path], tmp_path / "analyze")
        assert not result.problems
        primary = next(r for r in result.rows if (r.strategy, r.reference) == ("CUM", "DRL"))
        assert primary.final_error_m == pytest.approx(final.true_error_m, abs=1e-6)
        assert (tmp_path / "analyze" / "report.html").exists()


async def test_active_search_in_guided_control(tmp_path: Path) -> None:
    mission = active_mission()
    log_path = tmp_path / "flight.jsonl"
    await fly_stub(mission, log_path, control="guided")
    log = read_field_log(log_path)
    detail = check_active_log(log_path, mission)
    assert len(flown_sequence(log_path)) == detail["waypoint_index"] + 1 + PATTERN
    names = [e.name for e in log.events]
    assert "uploaded" not in names
    assert names[-3:] == ["survey_complete", "result", "return_to_launch"]


class MovedEmitter:
    """The simulated radio with an emitter that is moved to ``moved_to_enu_m`` by
    :meth:`move` (the shadowing stream goes on unchanged): as if someone carried the beacon
    away while the UAV re-planned around it."""

    knows_truth = False  # the truth changes, so no error against it is logged

    def __init__(self, mission: Mission, moved_to_enu_m: tuple[float, float, float]) -> None:
        self._here = radio_for(mission)
        self._there = radio_for(with_overrides(
            mission, {"radio.simulated_target_enu_m": moved_to_enu_m}))
        self.moved_at_read: int | None = None
        self.reads = 0

    def move(self) -> None:
        if self.moved_at_read is None:
            self.moved_at_read = self.reads

    async def read(self, position_enu_m: tuple[float, float, float], samples: int,
                   dwell_s: float) -> RadioReading:
        self.reads += 1
        # both draw, so the shadowing of the k-th reading is the same wherever the emitter is
        here = await self._here.read(position_enu_m, samples, dwell_s)
        there = await self._there.read(position_enu_m, samples, dwell_s)
        return here if self.moved_at_read is None else there

    async def close(self) -> None:
        await self._here.close()
        await self._there.close()


async def test_the_estimate_leaving_the_pattern_falls_back_to_the_lawnmower(
        tmp_path: Path) -> None:
    mission = active_mission()
    radio = MovedEmitter(mission, (280.0, 20.0, 0.0))
    log_path = tmp_path / "flight.jsonl"

    def console(line: str) -> None:
        if line.startswith("search: re-planned"):
            radio.move()

    await fly_stub(mission, log_path, console=console, radio=radio)
    log = read_field_log(log_path)
    assert log.damaged_lines == 0
    names = [e.name for e in log.events]
    assert names.count("search_replanned") == 1
    assert names.count("search_fallback") == 1
    replan = next(e for e in log.events if e.name == "search_replanned").detail
    fallback = next(e for e in log.events if e.name == "search_fallback").detail
    flown = replan["last_flown_waypoint_index"]
    assert flown >= replan["waypoint_index"]
    assert fallback["resume_waypoint_index"] == flown + 1
    assert fallback["distance_from_centre_m"] > 0
    # lawnmower up to the re-plan, the pattern up to the fallback (each as far as the vehicle
    # flew while the estimators decided), then the rest of the lawnmower; every waypoint
    # measured or reported lost
    sequence = flown_sequence(log_path)
    left = fallback["last_flown_waypoint_index"]
    assert left >= fallback["waypoint_index"]
    k = sequence.index(left)
    assert sequence[: flown + 1] == list(range(flown + 1))
    assert sequence[flown + 1: k + 1] == list(range(LAWNMOWER, left + 1))
    assert sequence[k + 1:] == list(range(flown + 1, LAWNMOWER))
    # the distance runs on along the planned path: back from the pattern to the lawnmower
    check_distances(log, mission, sequence)
    at_fallback = next(m for m in log.measurements
                       if m.waypoint_index == fallback["waypoint_index"])
    assert fallback["flight_distance_m"] == pytest.approx(at_fallback.flight_distance_m)
    assert names.count("uploaded") == 3
    assert names[-3:] == ["survey_complete", "result", "return_to_launch"]
    assert log.events[-3].detail["search"] == "fallback"


async def test_active_search_needs_a_control_that_can_replan(tmp_path: Path) -> None:
    mission = active_mission()
    options = FlightOptions(url="udpin://127.0.0.1:1", log_path=tmp_path / "f.jsonl",
                            strategy="CUM", reference="DRL", control="observe")
    with pytest.raises(ConfigError, match=r"^search\.mode: active search re-plans"):
        await fly(mission, options, radio=radio_for(mission))
    assert not (tmp_path / "f.jsonl").exists()
