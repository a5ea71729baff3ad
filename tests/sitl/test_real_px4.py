"""The paper survey flown against real PX4 v1.16 SITL (SIH quadrotor, headless) at 10x, in
mission and guided control, and an active search's mid-flight re-upload: every waypoint
measured where the vehicle passed it. Skipped in one line where ../shared/px4-sitl is absent
(a plain clone); CI has it and runs these idle and again under stress-ng --cpu 2."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from px4_sitl import MISSING, REPO_ROOT, Px4Sitl

from companion.config import Mission, load_mission
from companion.fieldlog import FieldLog, read_field_log
from companion.flight.options import Control, FlightOptions
from companion.flight.runner import fly
from companion.flight.summary import FlightSummary
from companion.flight.track import ALTITUDE_TOLERANCE_M
from companion.mission import parallel_track_enu_m

pytestmark = [pytest.mark.sitl, pytest.mark.skipif(MISSING is not None, reason=MISSING or "")]

SPEED = 10.0
LAWNMOWER = 121
LOST = ("waypoint_missed", "no_position", "no_reading", "radio_timeout", "radio_error")


@pytest.fixture
def px4(tmp_path: Path):
    """A fresh real PX4 at the missions' origin, 10 times real time."""
    with Px4Sitl(tmp_path / "px4", speed=SPEED) as sitl:
        yield sitl


async def _fly(px4: Px4Sitl, mission: Mission, log_path: Path,
               control: Control = "mission") -> tuple[FlightSummary, FieldLog]:
    summary = await fly(mission, FlightOptions(
        url=px4.url, log_path=log_path, strategy=mission.localization.strategy,
        reference=mission.localization.reference, control=control, mission_timeout_s=900.0),
        console=lambda _: None)
    return summary, read_field_log(log_path)


def _lost(log: FieldLog) -> list[tuple[str, object]]:
    return [(e.name, e.detail) for e in log.events if e.name in LOST]


def _check_positions(log: FieldLog, mission: Mission, planned: dict[int, np.ndarray]) -> None:
    """Each measurement where the vehicle passed its waypoint, at the altitude above home
    within the tolerance: the median pass within the acceptance radius and a metre, every one
    within three times the radius. PX4 cuts a sharp corner after a long leg (its trajectory
    turns for the next waypoint, 2.4 m on): an active pattern's waypoint 162, 130 degrees after
    a 95 m transit, was passed 4.0 and 4.5 m off in two CI runs, 1.9 m in others; a
    measurement at another pass would be tens of metres off."""
    gaps = []
    for m in log.measurements:
        gap = float(np.hypot(m.east_m - planned[m.waypoint_index][0],
                             m.north_m - planned[m.waypoint_index][1]))
        gaps.append(gap)
        assert gap <= 3.0 * mission.flight.acceptance_radius_m, (m.waypoint_index, gap)
        assert abs(m.alt_rel_m - mission.flight.altitude_m) <= ALTITUDE_TOLERANCE_M
    assert float(np.median(gaps)) <= mission.flight.acceptance_radius_m + 1.0


@pytest.mark.parametrize("control", ["mission", "guided"])
async def test_real_px4_measures_every_waypoint(px4: Px4Sitl, tmp_path: Path,
                                               control: Control) -> None:
    mission = load_mission(REPO_ROOT / "missions" / "paper.yaml")
    summary, log = await _fly(px4, mission, tmp_path / "flight.jsonl", control)
    assert log.damaged_lines == 0
    assert _lost(log) == []
    assert [m.waypoint_index for m in log.measurements] == list(range(LAWNMOWER))
    assert summary.measurements == LAWNMOWER
    lawnmower = parallel_track_enu_m(mission.survey.area(), mission.flight.altitude_m)
    _check_positions(log, mission, dict(enumerate(lawnmower)))
    assert [e.name for e in log.events][-3:] == ["survey_complete", "result",
                                                 "return_to_launch"]


async def test_real_px4_takes_an_active_search_mid_flight(px4: Px4Sitl, tmp_path: Path) -> None:
    """missions/field.yaml: the pattern uploaded in the air (PX4 holds, takes the new mission,
    flies it); the lawnmower to the last waypoint passed before it and the whole pattern
    measured."""
    mission = load_mission(REPO_ROOT / "missions" / "field.yaml")
    summary, log = await _fly(px4, mission, tmp_path / "flight.jsonl")
    assert log.damaged_lines == 0
    assert _lost(log) == []
    (replan,) = [e.detail for e in log.events if e.name == "search_replanned"]
    flown = replan["last_flown_waypoint_index"]
    pattern = list(range(LAWNMOWER, LAWNMOWER + len(replan["waypoints_enu_m"])))
    measured = [m.waypoint_index for m in log.measurements]
    fallback = [e.detail for e in log.events if e.name == "search_fallback"]
    if fallback:  # the estimate left the pattern: the rest of the lawnmower after it
        left = fallback[0]["last_flown_waypoint_index"]
        assert measured == [*range(flown + 1), *range(LAWNMOWER, left + 1),
                            *range(flown + 1, LAWNMOWER)]
    else:
        assert measured == [*range(flown + 1), *pattern]
    names = [e.name for e in log.events]
    assert names.count("uploaded") == 2 + len(fallback)
    assert names.count("mission_started") == 2 + len(fallback)
    lawnmower = parallel_track_enu_m(mission.survey.area(), mission.flight.altitude_m)
    planned = {**dict(enumerate(lawnmower)),
               **{i: np.array(p) for i, p in zip(pattern, replan["waypoints_enu_m"],
                                                 strict=True)}}
    _check_positions(log, mission, planned)
    assert summary.measurements == len(measured)
