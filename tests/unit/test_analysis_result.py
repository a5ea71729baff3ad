"""`companion analyze`'s result on a real field log written by the writer: the console's last
block, report.html's first section, the GeoJSON and KML `result` features, all one result."""

from __future__ import annotations

import html
import json
import math
import re
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
from test_analysis import write_synthetic_log

from companion.analysis.pipeline import analyze_logs
from companion.cli import main
from companion.geo import enu_to_wgs84, wgs84_to_enu
from companion.result import mgrs_reference, result_text

KML = "{http://www.opengis.net/kml/2.2}"


@pytest.fixture(scope="module")
def analysed(tmp_path_factory: pytest.TempPathFactory):
    tmp = tmp_path_factory.mktemp("result")
    log = write_synthetic_log(tmp / "flight.jsonl", primary=("ML", "SRL"))
    return analyze_logs([log], tmp / "out").analyses[0]


def test_the_result_is_the_primarys_final_estimate(analysed) -> None:
    replay, result = analysed.replay, analysed.result
    final = replay.primary.estimate_enu_m[-1]
    lat, lon, _ = enu_to_wgs84(final, replay.origin)
    assert (result.lat_deg, result.lon_deg) == pytest.approx((lat, lon), abs=1e-12)
    assert result.mgrs == mgrs_reference(float(lat), float(lon))
    assert result.radius_95_m == pytest.approx(float(replay.primary.radius95_m[-1]))
    assert result.radius_source == "posterior"  # the likelihood of every reading
    primary_row = next(r for r in analysed.rows if r.primary)
    assert result.held_since_m == primary_row.required_flight_distance_m
    assert result.state == ("held" if primary_row.required_flight_distance_m is not None
                            else "converging")
    assert result.measurements == len(replay.range_m)
    assert result.flight_distance_m == replay.flight_distance_m[-1]
    assert primary_row.radius_95_m == pytest.approx(result.radius_95_m)


def test_the_console_ends_with_the_result_block(tmp_path: Path,
                                                capsys: pytest.CaptureFixture[str]) -> None:
    log = write_synthetic_log(tmp_path / "flight.jsonl", truth=False)
    assert main(["analyze", str(log), "--out", str(tmp_path / "out"), "-q"]) == 0
    out = capsys.readouterr().out.strip().splitlines()
    head = next(i for i, line in enumerate(out) if line.startswith("Emitter: "))
    assert head == len(out) - 3  # the last line block
    assert re.match(r"Emitter: \d+\.\d{5} N \d+\.\d{5} W \(\d{2}[A-Z] [A-Z]{2} \d{5} \d{5}\), "
                    r"95 %: [\d.]+ m, ", out[head])
    assert out[-1].startswith("  theta 20 m judged on the 95 % radius (posterior)")
    # the estimators' rows come after the paper's eight, each group under its title
    paper, estimators = out.index("the paper's strategies:"), out.index("estimators:")
    strategies = [line.split()[1] for line in out[paper + 1:estimators]]
    assert strategies[0] == "CUM"
    assert "CLS" in strategies
    assert "ML" not in strategies
    assert out[estimators + 1].split()[1] == "WLLS"


def test_report_shows_the_result_first(analysed) -> None:
    text = (analysed.exports["geojson"].parent.parent / "report.html").read_text()
    assert f'<pre class="result">{html.escape(result_text(analysed.result))}</pre>' in text
    assert text.index('id="result"') < text.index("<table>")


def test_geojson_result_feature_and_circle(analysed) -> None:
    doc = json.loads(analysed.exports["geojson"].read_text())
    kinds = [f["properties"]["kind"] for f in doc["features"]]
    assert kinds[:2] == ["result", "result_circle"]
    point, circle = doc["features"][:2]
    result = analysed.result
    assert point["properties"]["radius_95_m"] == pytest.approx(result.radius_95_m)
    assert point["properties"]["state"] == result.state
    assert point["properties"]["text"] == result_text(result)
    lon, lat, _ = point["geometry"]["coordinates"]
    assert (lat, lon) == pytest.approx((result.lat_deg, result.lon_deg), abs=1e-7)
    ring = np.array(circle["geometry"]["coordinates"][0])
    assert ring[0].tolist() == ring[-1].tolist()
    enu = wgs84_to_enu(ring[:, 1], ring[:, 0], ring[:, 2], analysed.replay.origin)
    centre = analysed.replay.primary.estimate_enu_m[-1]
    distance = np.hypot(enu[:, 0] - centre[0], enu[:, 1] - centre[1])
    assert distance == pytest.approx(np.full(len(ring), result.radius_95_m), abs=1e-3)
    # RFC 7946: an exterior ring is counter-clockwise (positive shoelace area)
    area = 0.5 * np.sum(enu[:-1, 0] * enu[1:, 1] - enu[1:, 0] * enu[:-1, 1])
    assert area == pytest.approx(math.pi * result.radius_95_m**2, rel=0.01)


def test_kml_result_placemark_has_point_and_polygon(analysed) -> None:
    root = ET.parse(analysed.exports["kml"]).getroot()
    mark = root.find(f"{KML}Document/{KML}Placemark")
    assert mark is not None
    assert mark.findtext(f"{KML}name") == "result"
    assert mark.findtext(f"{KML}description") == result_text(analysed.result)
    data = {d.get("name"): d.findtext(f"{KML}value") for d in mark.iter(f"{KML}Data")}
    assert float(data["radius_95_m"]) == pytest.approx(analysed.result.radius_95_m)
    point = mark.findtext(f"{KML}MultiGeometry/{KML}Point/{KML}coordinates")
    assert point is not None
    lon, lat, _ = map(float, point.split(","))
    assert (lat, lon) == pytest.approx((analysed.result.lat_deg, analysed.result.lon_deg),
                                       abs=1e-7)
    ring = mark.findtext(f".//{KML}Polygon/{KML}outerBoundaryIs/{KML}LinearRing/"
                         f"{KML}coordinates")
    assert ring is not None
    assert len(ring.split()) == 73
