"""`companion analyze` on synthetic field logs written with FieldLogWriter: the summary against
an independent recomputation, the figures, the map's artists, the path-loss fit, the exports."""

from __future__ import annotations

import csv
import itertools
import json
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
from matplotlib.image import imread

from companion.analysis import replay_log, summarize
from companion.analysis.exports import write_exports
from companion.analysis.figures import (
    FIGURES,
    error_figure,
    map_figure,
    other_errors_figure,
    path_loss_fit,
    rssi_figure,
    write_figures,
)
from companion.analysis.pipeline import analyze_logs
from companion.analysis.summary import replay_result
from companion.config import Mission, load_mission, with_overrides
from companion.fieldlog import FieldLogWriter, Measurement, read_field_log
from companion.geo import GeoOrigin, enu_to_wgs84
from companion.localization import REFERENCES, STRATEGIES, History, Tracker, make_strategy
from companion.localization.strategies import PAPER_STRATEGIES
from companion.mission import flight_distance_m, parallel_track_enu_m

REPO = Path(__file__).resolve().parents[2]
KML = "{http://www.opengis.net/kml/2.2}"


def paper_mission(**overrides: object) -> Mission:
    return with_overrides(load_mission(REPO / "missions" / "paper.yaml"),
                          {"radio.shadowing_sigma_db": 2.0, **overrides})


def write_synthetic_log(path: Path, mission: Mission | None = None, *, seed: int = 3,
                        truth: bool = True, count: int | None = None,
                        primary: tuple[str, str] = ("CUM", "DRL")) -> Path:
    """A field log of the paper's survey flown exactly, with seeded shadowing: a header and one
    measurement per waypoint (no estimates: the analysis replays them)."""
    mission = mission or paper_mission()
    o = mission.origin
    origin = GeoOrigin(lat_deg=o.lat_deg or 0.0, lon_deg=o.lon_deg or 0.0, alt_m=o.alt_m)
    enu = parallel_track_enu_m(mission.survey.area(), mission.flight.altitude_m)[:count]
    distance = flight_distance_m(enu)
    target = np.asarray(mission.radio.simulated_target_enu_m)
    true_range = np.linalg.norm(enu - target, axis=1)
    channel = mission.radio.channel()
    rssi = channel.sample_rssi_dbm(true_range, np.random.default_rng(seed))
    geo = enu_to_wgs84(np.column_stack([enu[:, :2], np.zeros(len(enu))]), origin)  # as fly
    header = {"tool_version": "test", "started_utc": "2026-01-01T00:00:00+00:00",
              "mission": mission.model_dump(mode="json"),
              "origin": {"lat_deg": origin.lat_deg, "lon_deg": origin.lon_deg,
                         "alt_m": origin.alt_m},
              "primary": {"strategy": primary[0], "reference": primary[1]}}
    with FieldLogWriter(path, header) as w:
        for i, p in enumerate(enu):
            w.write(Measurement(
                waypoint_index=i, t_mono_s=float(i), t_utc="2026-01-01T00:00:00+00:00",
                lat_deg=float(geo[i, 0]), lon_deg=float(geo[i, 1]), alt_rel_m=float(p[2]),
                east_m=float(p[0]), north_m=float(p[1]), up_m=float(p[2]),
                rssi_dbm=float(rssi[i]), range_m=float(channel.distance_m(rssi[i])), samples=1,
                flight_distance_m=float(distance[i]),
                true_range_m=float(true_range[i]) if truth else None))
    return path


@pytest.fixture(scope="module")
def flight_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_synthetic_log(tmp_path_factory.mktemp("log") / "flight.jsonl")


def oracle_rows(path: Path) -> dict[tuple[str, str], dict[str, float | int | None]]:
    """Recompute the summary from the log's measurements with the trackers themselves and the
    paper's rules written out as loops."""
    log = read_field_log(path)
    mission = paper_mission()
    loc = mission.localization
    ms = log.measurements
    positions = np.array([[m.east_m, m.north_m, m.up_m] for m in ms])
    ranges = np.array([m.range_m for m in ms])
    distance = [m.flight_distance_m for m in ms]
    truth = np.asarray(mission.radio.simulated_target_enu_m)
    out: dict[tuple[str, str], dict[str, float | int | None]] = {}
    for s in STRATEGIES:
        for r in REFERENCES:
            tracker = Tracker(make_strategy(s), r, loc.solver(mission.survey), (), loc.target_up_m)
            errors, fresh = [], []
            for n in range(1, len(ms) + 1):
                step = tracker.update(History(positions[:n], ranges[:n]))
                errors.append(float(np.linalg.norm(step.estimate_enu_m - truth)))
                fresh.append(bool(step.fix.ok))
            below = [e < loc.threshold_m for e in errors]  # NaN compares False
            required = None
            if below[-1]:
                k = len(below) - 1
                while k > 0 and below[k - 1]:
                    k -= 1
                required = distance[k]
            rises = sum(1 for a, b in itertools.pairwise(errors)
                        if b >= a + loc.reliability_beta_m)
            out[(s, r)] = {"final": errors[-1], "required": required,
                           "gamma": 1.0 / max(rises, 1), "no_fix": fresh[2:].count(False)}
    return out


def test_summary_equals_a_recomputation_from_the_measurements(flight_log: Path) -> None:
    rows = summarize(replay_log(read_field_log(flight_log)))
    oracle = oracle_rows(flight_log)
    assert {(r.strategy, r.reference) for r in rows} == set(oracle)
    assert (rows[0].strategy, rows[0].reference, rows[0].primary) == ("CUM", "DRL", True)
    for r in rows:
        o = oracle[(r.strategy, r.reference)]
        assert r.error_source == "truth"
        assert r.final_error_m == pytest.approx(o["final"], abs=1e-9)
        assert r.required_flight_distance_m == o["required"]
        assert r.reliability == pytest.approx(o["gamma"])
        assert r.no_fix == o["no_fix"]
        assert r.scored == 119
    # CUM localizes the paper's fixed target: it must get below theta and stay there
    cum = next(r for r in rows if r.strategy == "CUM" and r.reference == "DRL")
    assert cum.required_flight_distance_m is not None


def test_without_truth_the_criteria_use_the_predicted_error(tmp_path: Path) -> None:
    path = write_synthetic_log(tmp_path / "blind.jsonl", truth=False)
    replay = replay_log(read_field_log(path))
    assert replay.truth_enu_m is None
    rows = summarize(replay)
    assert all(r.error_source == "predicted" and r.final_error_m is None for r in rows)
    cum = rows[0]
    assert cum.predicted_error_m == pytest.approx(replay.primary.predicted_error_m[-1])
    assert cum.predicted_error_m is not None
    assert cum.predicted_error_m > 0


def test_every_figure_is_written_and_not_blank(flight_log: Path, tmp_path: Path) -> None:
    paths = write_figures(replay_log(read_field_log(flight_log)), tmp_path)
    assert set(paths) == set(FIGURES)
    for path in paths.values():
        pixels = imread(path)
        assert pixels.shape[0] > 300
        assert pixels.shape[1] > 300
        assert float(pixels[..., :3].var()) > 1e-3, path


def _artist(ax, label: str):
    found = [a for a in [*ax.lines, *ax.collections] if a.get_label() == label]
    assert len(found) == 1, label
    return found[0]


def test_the_maps_points_are_the_logged_ones(flight_log: Path) -> None:
    log = read_field_log(flight_log)
    replay = replay_log(log)
    ax = map_figure(replay).axes[0]
    logged = np.array([[m.east_m, m.north_m] for m in log.measurements])
    np.testing.assert_array_equal(_artist(ax, "trajectory").get_xydata(), logged)
    measured = _artist(ax, "measurements")
    np.testing.assert_array_equal(measured.get_offsets(), logged)
    np.testing.assert_array_equal(measured.get_array(), [m.rssi_dbm for m in log.measurements])
    np.testing.assert_array_equal(_artist(ax, "truth").get_offsets(), [[150.0, 150.0]])
    finals = np.array([t.estimate_enu_m[-1, :2] for t in replay.tracks])
    np.testing.assert_array_equal(_artist(ax, "final estimates").get_offsets(), finals)
    over_time = _artist(ax, "CUM/DRL over time").get_xydata()
    np.testing.assert_array_equal(over_time, replay.primary.estimate_enu_m[:, :2])
    names = {t.name for t in replay.tracks}
    ellipses = [p for p in ax.patches if p.get_gid() in names]
    assert ellipses, "final estimates have their stated 95 % ellipses"
    for e in ellipses:  # each the 95 % contour of its track's own covariance
        track = next(t for t in replay.tracks if t.name == e.get_gid())
        semi_axes = np.sqrt(5.991 * np.linalg.eigvalsh(track.covariance_m2[-1]))
        assert sorted([e.width / 2, e.height / 2]) == pytest.approx(semi_axes, rel=1e-3)
    result = replay_result(replay)
    (circle,) = [p for p in ax.patches if p.get_gid() == "result_circle"]
    assert circle.radius == pytest.approx(result.radius_95_m)
    assert circle.center == pytest.approx((result.east_m, result.north_m))


def test_rssi_figure_draws_the_fitted_path_loss(tmp_path: Path) -> None:
    mission = paper_mission(**{"radio.shadowing_sigma_db": 3.0,
                               "radio.path_loss.exponent": 2.7})
    replay = replay_log(read_field_log(write_synthetic_log(tmp_path / "f.jsonl", mission)))
    fit = path_loss_fit(replay)
    assert fit is not None
    assert fit.readings == 121
    channel = mission.radio.channel()
    # the readings' own least squares (numpy's polyfit) on the true distances
    true = np.array([m.true_range_m for m in replay.log.measurements])
    slope, intercept = np.polyfit(np.log10(true), replay.rssi_dbm, 1)
    assert fit.exponent == pytest.approx(-slope / 10)
    assert fit.pl0_db == pytest.approx(20.0 - intercept)
    assert fit.exponent == pytest.approx(2.7, abs=0.3)
    assert fit.pl0_db == pytest.approx(channel.pl0_db, abs=5.0)
    assert fit.sigma_db == pytest.approx(3.0, abs=0.6)
    ax = rssi_figure(replay).axes[0]
    (line,) = [ln for ln in ax.lines if ln.get_label().startswith("fit: ")]
    d, rssi = line.get_xydata().T
    np.testing.assert_allclose(rssi, intercept + slope * np.log10(d), atol=1e-9)
    assert f"exponent {fit.exponent:.2f}" in line.get_label()


def test_exports_parse_with_the_standard_library(flight_log: Path, tmp_path: Path) -> None:
    log = read_field_log(flight_log)
    replay = replay_log(log)
    paths = write_exports(replay, tmp_path, replay_result(replay))
    doc = json.loads(paths["geojson"].read_text())
    kinds = [f["properties"]["kind"] for f in doc["features"]]
    assert kinds.count("trajectory") == 1
    assert kinds.count("truth") == 1
    points = [f for f in doc["features"] if f["properties"]["kind"] == "measurement"]
    assert [p["properties"]["rssi_dbm"] for p in points] == [m.rssi_dbm for m in log.measurements]
    for p, m in zip(points, log.measurements, strict=True):
        lon, lat, _ = p["geometry"]["coordinates"]
        assert (lat, lon) == pytest.approx((m.lat_deg, m.lon_deg), abs=1e-7)
    assert kinds.count("final_estimate") == len(STRATEGIES) * len(REFERENCES)
    root = ET.parse(paths["kml"]).getroot()
    assert root.tag == f"{KML}kml"
    folders = {f.findtext(f"{KML}name"): f for f in root.iter(f"{KML}Folder")}
    assert len(folders["measurements"].findall(f"{KML}Placemark")) == len(log.measurements)
    truth = folders["truth"].find(f".//{KML}coordinates")
    assert truth is not None
    assert truth.text is not None
    lon, lat, _ = map(float, truth.text.split(","))
    expected = enu_to_wgs84(replay.truth_enu_m, replay.origin)
    assert (lat, lon) == pytest.approx((expected[0], expected[1]), abs=1e-7)
    with paths["measurements"].open() as f:
        assert len(list(csv.DictReader(f))) == len(log.measurements)
    with paths["estimates"].open() as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == len(log.measurements) * len(STRATEGIES) * len(REFERENCES)
    last = [r for r in rows if r["strategy"] == "CUM" and r["reference"] == "DRL"][-1]
    assert float(last["east_m"]) == pytest.approx(replay.primary.estimate_enu_m[-1, 0])


def test_several_logs_side_by_side(tmp_path: Path) -> None:
    a = write_synthetic_log(tmp_path / "a" / "flight.jsonl", seed=1)
    b = write_synthetic_log(tmp_path / "b" / "flight.jsonl", seed=2, primary=("CLS", "SRL"))
    result = analyze_logs([a, b], tmp_path / "out")
    assert not result.problems
    assert [x.replay.primary.name for x in result.analyses] == ["CUM/DRL", "CLS/SRL"]
    assert {p.parent.name for x in result.analyses for p in x.figures.values()} == {
        "flight", "flight-2"}
    assert result.report is not None
    html = result.report.read_text()
    assert html.count('<div class="log">') == 2
    assert html.count("data:image/png;base64,") == 2 * len(FIGURES) + 1  # + comparison
    assert result.comparison is not None
    assert float(imread(result.comparison)[..., :3].var()) > 1e-3
    assert "src=\"http" not in html
    assert "<link" not in html
    assert result.summary_csv is not None
    with result.summary_csv.open() as f:
        assert len(list(csv.DictReader(f))) == 2 * len(STRATEGIES) * len(REFERENCES)


def test_error_figures_split_the_headline_from_the_rest(flight_log: Path) -> None:
    """The first figure: the primary, the paper's best and every estimator; the second the
    paper's other strategies; together each strategy once per panel, in one colour, and
    every line says whether it is a true or a predicted error."""
    replay = replay_log(read_field_log(flight_log))
    figures = [error_figure(replay), other_errors_figure(replay)]
    panels = [[{line.get_label(): line.get_color() for line in ax.lines if
                line.get_label() != "theta"} for ax in fig.axes if ax.lines] for fig in figures]
    assert all(len(p) == len(REFERENCES) for p in panels)
    for k in range(len(REFERENCES)):
        labels = {**panels[0][k], **panels[1][k]}
        assert len(labels) == len(panels[0][k]) + len(panels[1][k])  # no strategy twice
        assert {label.split(",")[0].split(" ")[0] for label in labels} == set(STRATEGIES)
        assert all(label.endswith((", true", ", predicted")) for label in labels)
    first = {label.split(",")[0].split(" ")[0] for label in panels[0][0]}
    assert first >= set(STRATEGIES) - set(PAPER_STRATEGIES)  # every estimator
    assert replay.primary.strategy in {label.split(",")[0].split(" ")[0]
                                       for panel in panels[0] for label in panel}
    assert len(first & set(PAPER_STRATEGIES)) >= 1  # the paper's best
    assert any("(primary)" in label for panel in panels[0] for label in panel)


def test_the_map_frames_the_survey_and_labels_the_result(flight_log: Path) -> None:
    replay = replay_log(read_field_log(flight_log))
    fig = map_figure(replay)
    ax = fig.axes[0]
    area = _artist(ax, "survey area").get_xydata()
    x0, x1 = ax.get_xlim()
    y0, y1 = ax.get_ylim()
    assert x0 <= area[:, 0].min()
    assert area[:, 0].max() <= x1
    assert y0 <= area[:, 1].min()
    assert area[:, 1].max() <= y1
    labels = [t.get_text() for t in ax.texts if t.get_gid() == "final label"]
    assert any(f"{replay.primary.name} (result)" in text for text in labels)
    far = [t.name for t in replay.tracks if np.isfinite(t.estimate_enu_m[-1]).all()
           and not (x0 <= t.estimate_enu_m[-1, 0] <= x1 and y0 <= t.estimate_enu_m[-1, 1] <= y1)]
    notes = [t.get_text() for t in ax.texts if t.get_gid() == "clipped"]
    assert bool(far) == bool(notes)
    assert all(name in notes[0] for name in far)
    geodetic = ax.child_axes  # the secondary axes beside the metres
    assert {a.get_xlabel() or a.get_ylabel() for a in geodetic} == {"longitude (deg)",
                                                                    "latitude (deg)"}
