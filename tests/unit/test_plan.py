"""`companion plan`: the survey as QGroundControl .plan, QGC WPL 110 .waypoints (read back with
pymavlink's mavwp) and GeoJSON; the console line; one-line errors."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from pymavlink import mavwp

from companion.cli import main
from companion.config import load_mission
from companion.geo import GeoOrigin, enu_to_wgs84
from companion.mission import parallel_track_enu_m

REPO = Path(__file__).resolve().parents[2]
PAPER = REPO / "missions" / "paper.yaml"


def expected_waypoints(mission_path: Path = PAPER) -> np.ndarray:
    """Our survey, (N, 3) lat_deg, lon_deg, alt_rel_m, from the planner and pymap3d directly."""
    m = load_mission(mission_path)
    enu = parallel_track_enu_m(m.survey.area(), m.flight.altitude_m)
    origin = GeoOrigin(lat_deg=m.origin.lat_deg or 0, lon_deg=m.origin.lon_deg or 0,
                       alt_m=m.origin.alt_m)
    geo = enu_to_wgs84(np.column_stack([enu[:, :2], np.zeros(len(enu))]), origin)
    return np.column_stack([geo[:, :2], enu[:, 2]])


def plan(capsys: pytest.CaptureFixture[str], *args: str | Path) -> tuple[int, str, str]:
    code = main(["plan", *map(str, args)])
    out, err = capsys.readouterr()
    return code, out, err


@pytest.fixture
def planned(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> tuple[Path, str]:
    code, out, err = plan(capsys, PAPER, "--out", tmp_path)
    assert (code, err) == (0, "")
    return tmp_path, out


def test_prints_count_length_and_time(planned: tuple[Path, str]) -> None:
    _, out = planned
    # home is the first waypoint's corner; back from (300, 300) m is 424 m
    assert out.splitlines()[0] == ("121 waypoints, survey 3600 m + transit 424 m from and to "
                                   "home, about 6.7 min at 10 m/s (climb, turns and landing "
                                   "not included)")


def test_waypoints_file_reads_back_with_pymavlink(planned: tuple[Path, str]) -> None:
    out_dir, _ = planned
    text = (out_dir / "paper.waypoints").read_text()
    assert text.startswith("QGC WPL 110\n")
    loader = mavwp.MAVWPLoader()
    assert loader.load(str(out_dir / "paper.waypoints")) == 125
    home = loader.wp(0)
    assert (home.seq, home.current, home.frame, home.command) == (0, 1, 0, 16)
    assert (home.x, home.y, home.z) == pytest.approx((35.7275, -78.696, 0.0))
    assert (loader.wp(1).command, loader.wp(2).command) == (22, 178)
    assert loader.wp(2).param2 == 10  # DO_CHANGE_SPEED to flight.speed_m_s
    wps = [loader.wp(i) for i in range(loader.count()) if loader.wp(i).command == 16][1:]
    got = np.array([[w.x, w.y, w.z] for w in wps])
    np.testing.assert_allclose(got, expected_waypoints(), atol=1e-8)
    assert all(w.frame == 3 and w.param2 == 2 for w in wps)  # relative alt, acceptance radius
    assert loader.wp(124).command == 20  # then NAV_RETURN_TO_LAUNCH


def test_plan_file_is_qgc_json(planned: tuple[Path, str]) -> None:
    out_dir, _ = planned
    doc = json.loads((out_dir / "paper.plan").read_text())
    assert (doc["fileType"], doc["version"], doc["mission"]["version"]) == ("Plan", 1, 2)
    assert doc["mission"]["plannedHomePosition"] == [35.7275, -78.696, 0.0]
    items = doc["mission"]["items"]
    assert [i["doJumpId"] for i in items] == list(range(1, 125))
    wps = np.array([i["params"][4:7] for i in items if i["command"] == 16])
    np.testing.assert_allclose(wps, expected_waypoints(), atol=1e-8)
    assert items[-1]["command"] == 20  # the survey ends with NAV_RETURN_TO_LAUNCH
    (fence,) = doc["geoFence"]["circles"]
    assert fence == {"circle": {"center": [35.7275, -78.696], "radius": 1000.0},
                     "inclusion": True, "version": 1}  # flight.max_distance_from_home_m


@pytest.mark.parametrize(("end", "last"), [("land", 21), ("none", 16)])
def test_the_end_item_is_chosen(tmp_path: Path, capsys: pytest.CaptureFixture[str], end: str,
                                last: int) -> None:
    code, _, err = plan(capsys, PAPER, "--out", tmp_path, "--end", end)
    assert (code, err) == (0, "")
    items = json.loads((tmp_path / "paper.plan").read_text())["mission"]["items"]
    assert items[-1]["command"] == last
    if end == "land":  # at the last waypoint, on the ground
        np.testing.assert_allclose(items[-1]["params"][4:7],
                                   [*expected_waypoints()[-1, :2], 0.0], atol=1e-8)
    loader = mavwp.MAVWPLoader()
    loader.load(str(tmp_path / "paper.waypoints"))
    assert loader.wp(loader.count() - 1).command == last


def test_geojson_has_area_and_waypoints(planned: tuple[Path, str]) -> None:
    out_dir, _ = planned
    doc = json.loads((out_dir / "paper.geojson").read_text())
    area = [f for f in doc["features"] if f["properties"]["kind"] == "survey_area"]
    ring = area[0]["geometry"]["coordinates"][0]
    assert len(ring) == 5
    (home,) = [f for f in doc["features"] if f["properties"]["kind"] == "home"]
    assert home["geometry"]["coordinates"] == [-78.696, 35.7275, 0.0]
    assert ring[0] == ring[-1]
    points = [f for f in doc["features"] if f["properties"]["kind"] == "waypoint"]
    got = np.array([[p["geometry"]["coordinates"][1], p["geometry"]["coordinates"][0],
                     p["geometry"]["coordinates"][2]] for p in points])
    np.testing.assert_allclose(got, expected_waypoints(), atol=1e-8)
    lats, lons = [c[1] for c in ring], [c[0] for c in ring]
    assert min(lats) <= got[:, 0].min()
    assert got[:, 0].max() <= max(lats) + 1e-9
    assert min(lons) <= got[:, 1].min()
    assert got[:, 1].max() <= max(lons) + 1e-9


def test_home_origin_needs_home(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    mission = tmp_path / "m.yaml"
    mission.write_text("name: h\norigin: {home: true}\nsurvey: {width_m: 60, height_m: 30}\n")
    code, _, err = plan(capsys, mission, "--out", tmp_path)
    assert code == 2
    assert err == ("ConfigError: --home: the mission's origin is the vehicle's home; "
                   "give --home LAT,LON,ALT\n")
    code, out, err = plan(capsys, mission, "--out", tmp_path, "--home", "47.39,8.54,488")
    assert (code, err) == (0, "")
    assert out.startswith("6 waypoints, survey 150 m + transit 30 m")  # 60 + 30 + 60; 0 + 30
    loader = mavwp.MAVWPLoader()
    loader.load(str(tmp_path / "h.waypoints"))
    assert (loader.wp(0).x, loader.wp(0).y, loader.wp(0).z) == pytest.approx((47.39, 8.54, 488))


@pytest.mark.parametrize("home", ["47.39", "a,b,c", "95,8,0"])
def test_bad_home_is_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                              home: str) -> None:
    code, _, err = plan(capsys, PAPER, "--out", tmp_path, "--home", home)
    assert code == 2
    assert err == (f"ConfigError: --home: expected LAT,LON,ALT in degrees and metres, "
                   f"got {home!r}\n")


def test_geofence_is_checked(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, _, err = plan(capsys, PAPER, "--out", tmp_path, "--home", "35.70,-78.696,0")
    assert code == 2
    assert err.startswith("ConfigError: flight.max_distance_from_home_m: the survey reaches")
