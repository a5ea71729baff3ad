"""`companion analyze` on the log of a real stub flight (MAVSDK flying sitl_stub), and
`companion plan`'s files imported by MAVSDK's own mission importers."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from matplotlib.image import imread
from test_companion_fly import fly_stub, paper_mission

from companion.analysis.figures import map_figure
from companion.analysis.pipeline import analyze_logs
from companion.cli import main
from companion.fieldlog import read_field_log
from companion.flight.stub_process import StubProcess
from companion.flight.vehicle import MavsdkVehicle
from companion.localization import REFERENCES, STRATEGIES

pytestmark = pytest.mark.sitl

REPO = Path(__file__).resolve().parents[2]


def logged_criteria(path: Path) -> dict[tuple[str, str], dict[str, object]]:
    """The paper's criteria recomputed as loops from the estimates the live flight logged."""
    log = read_field_log(path)
    loc = log.header["mission"]["localization"]
    theta, beta = loc["threshold_m"], loc["reliability_beta_m"]
    distance = [m.flight_distance_m for m in log.measurements]
    out: dict[tuple[str, str], dict[str, object]] = {}
    for s in STRATEGIES:
        for r in REFERENCES:
            recs = sorted((e for e in log.estimates if (e.strategy, e.reference) == (s, r)),
                          key=lambda e: e.measurement_index)
            err = [np.nan if e.true_error_m is None else e.true_error_m for e in recs]
            below = [e < theta for e in err]
            k = len(below)
            while k > 0 and below[k - 1]:
                k -= 1
            rises = sum(1 for i in range(1, len(err)) if err[i] >= err[i - 1] + beta)
            out[(s, r)] = {"final": err[-1], "required": distance[k] if below[-1] else None,
                           "gamma": 1 / max(rises, 1),
                           "no_fix": sum(1 for e in recs[2:] if not e.ok)}
    return out


async def test_analyze_a_stub_flight(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    log_path = tmp_path / "flight.jsonl"
    await fly_stub(paper_mission(), log_path)
    result = analyze_logs([log_path], tmp_path / "out")
    assert not result.problems
    expected = logged_criteria(log_path)
    for row in result.rows:
        e = expected[(row.strategy, row.reference)]
        assert row.final_error_m == pytest.approx(e["final"], abs=1e-6)
        assert row.required_flight_distance_m == e["required"]
        assert row.reliability == pytest.approx(e["gamma"])
        assert row.no_fix == e["no_fix"]
    cum = result.rows[0]
    assert (cum.strategy, cum.reference, cum.primary) == ("CUM", "DRL", True)
    assert cum.final_error_m is not None
    assert cum.final_error_m < 20
    (analysis,) = result.analyses
    for png in analysis.figures.values():
        assert float(imread(png)[..., :3].var()) > 1e-3, png
    geo = json.loads(analysis.exports["geojson"].read_text())
    logged = read_field_log(log_path).measurements
    points = [f["geometry"]["coordinates"] for f in geo["features"]
              if f["properties"]["kind"] == "measurement"]
    np.testing.assert_allclose([[p[1], p[0]] for p in points],
                               [[m.lat_deg, m.lon_deg] for m in logged], atol=1e-7)
    ax = map_figure(analysis.replay).axes[0]
    flown = np.array([[m.east_m, m.north_m] for m in logged])
    (trajectory,) = [line for line in ax.lines if line.get_label() == "trajectory"]
    np.testing.assert_array_equal(trajectory.get_xydata(), flown)
    (measured,) = [c for c in ax.collections if c.get_label() == "measurements"]
    np.testing.assert_array_equal(measured.get_offsets(), flown)
    np.testing.assert_array_equal(measured.get_array(), [m.rssi_dbm for m in logged])
    # and through the CLI, with the same numbers on the console
    assert main(["analyze", str(log_path), "--out", str(tmp_path / "cli")]) == 0
    out = capsys.readouterr().out
    lines = out.splitlines()
    primary_row = lines[lines.index("the paper's strategies:") + 1]  # the primary leads
    assert "CUM" in primary_row
    assert f"{cum.final_error_m:8.1f}" in primary_row


@pytest.fixture(scope="module")
def plan_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("plan")
    assert main(["plan", str(REPO / "missions" / "paper.yaml"), "--out", str(out)]) == 0
    return out


def our_waypoints(plan_dir: Path) -> np.ndarray:
    doc = json.loads((plan_dir / "paper.geojson").read_text())
    return np.array([[f["geometry"]["coordinates"][1], f["geometry"]["coordinates"][0],
                      f["geometry"]["coordinates"][2]] for f in doc["features"]
                     if f["properties"]["kind"] == "waypoint"])


def _positions(items: list) -> np.ndarray:
    return np.array([[i.x * 1e-7, i.y * 1e-7, i.z] for i in items
                     if i.command == 16 and i.frame == 3])


async def test_mavsdk_imports_the_plan_and_the_waypoints(plan_dir: Path) -> None:
    expected = our_waypoints(plan_dir)
    assert len(expected) == 121
    with StubProcess(35.7275, -78.696, 0.0, speedup=20) as stub:
        async with MavsdkVehicle(stub.url) as vehicle:
            qgc = await vehicle.mission_raw.import_qgroundcontrol_mission(
                str(plan_dir / "paper.plan"))
            wpl = await vehicle.mission_raw.import_mission_planner_mission(
                str(plan_dir / "paper.waypoints"))
    for items in (qgc.mission_items, wpl.mission_items):
        np.testing.assert_allclose(_positions(items), expected, atol=2e-7)  # 1e-7 deg ints
    assert [i.command for i in qgc.mission_items[:2]] == [22, 178]
    assert qgc.mission_items[-1].command == wpl.mission_items[-1].command == 20  # RTL
    (fence,) = qgc.geofence_items  # the .plan's geoFence: MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION
    assert (fence.command, fence.param1, fence.x, fence.y) == (5003, 1000.0, 357275000,
                                                               -786960000)
    home = wpl.mission_items[0]
    assert (home.seq, home.frame, home.command) == (0, 0, 16)
