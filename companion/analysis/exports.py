"""Exports of a replayed flight: GeoJSON and KML (the result first, trajectory, measurements
with RSSI, final estimates, the primary estimate over time, truth) and CSV of measurements and
estimates.

The ``result`` feature (:mod:`companion.result`) is a point at the primary's estimate carrying
the result's fields as properties (``radius_95_m``, ``radius_source``, ``state``, ``mgrs``, ...;
a null geometry before the first fix), and its 95 % circle a polygon: in GeoJSON a second
feature of kind ``result_circle``, in KML the same placemark's MultiGeometry.

Coordinates are WGS84: GeoJSON positions are ``[lon_deg, lat_deg, alt_m]`` (RFC 7946 order),
KML ``lon,lat,alt``; altitudes are metres on the origin's datum (``alt_m`` of the header origin
plus ENU up). Estimates are the replay's (equal to the logged ones for an intact log).
"""

from __future__ import annotations

import csv
import json
import math
import xml.etree.ElementTree as ET
from dataclasses import fields
from pathlib import Path
from typing import Any

import numpy as np

from companion.analysis.replay import Replay
from companion.fieldlog import Measurement
from companion.geo import enu_to_wgs84
from companion.localization.metrics import FloatArray
from companion.result import Result, result_text

KML_NS = "http://www.opengis.net/kml/2.2"


def _lonlatalt(replay: Replay, enu_m: FloatArray) -> list[list[float]]:
    """ENU metres (N, 3) to rounded ``[lon_deg, lat_deg, alt_m]`` rows."""
    geo = enu_to_wgs84(enu_m, replay.origin).reshape(-1, 3)
    return [[round(float(g[1]), 8), round(float(g[0]), 8), round(float(g[2]), 2)] for g in geo]


def _finite_rows(enu_m: FloatArray) -> FloatArray:
    return enu_m[np.isfinite(enu_m).all(axis=1)]


def _feature(geometry: dict[str, Any], **properties: Any) -> dict[str, Any]:
    return {"type": "Feature", "geometry": geometry, "properties": properties}


CIRCLE_POINTS = 72
"""Vertices of the 95 % circle's polygon."""


def _circle_enu_m(replay: Replay, result: Result) -> FloatArray | None:
    """The result's 95 % circle about the primary's final estimate, closed counter-clockwise
    (ENU metres, (CIRCLE_POINTS + 1, 3)); None without an estimate or a radius."""
    centre = replay.primary.estimate_enu_m[-1]
    if result.radius_95_m is None or not np.isfinite(centre).all():
        return None
    t = np.linspace(0.0, 2.0 * np.pi, CIRCLE_POINTS + 1)
    ring = np.column_stack([centre[0] + result.radius_95_m * np.cos(t),
                            centre[1] + result.radius_95_m * np.sin(t),
                            np.full(len(t), centre[2])])
    ring[-1] = ring[0]
    return ring


def result_features(replay: Replay, result: Result) -> list[dict[str, Any]]:
    """The ``result`` feature (a point, null before the first fix) and, with a radius, its
    ``result_circle`` polygon."""
    centre = replay.primary.estimate_enu_m[-1]
    point = ({"type": "Point", "coordinates": _lonlatalt(replay, centre)[0]}
             if np.isfinite(centre).all() else None)
    out = [{"type": "Feature", "geometry": point,
            "properties": {"kind": "result", **result.record()}}]
    ring = _circle_enu_m(replay, result)
    if ring is not None:
        out.append(_feature({"type": "Polygon", "coordinates": [_lonlatalt(replay, ring)]},
                            kind="result_circle", estimator=result.estimator,
                            radius_95_m=result.radius_95_m,
                            radius_source=result.radius_source))
    return out


def geojson(replay: Replay, result: Result) -> dict[str, Any]:
    """A GeoJSON FeatureCollection of the flight, the result first (``properties.kind``
    names each feature)."""
    features = [*result_features(replay, result),
                _feature({"type": "LineString",
                          "coordinates": _lonlatalt(replay, replay.anchors_enu_m)},
                         kind="trajectory")]
    coords = _lonlatalt(replay, replay.anchors_enu_m)
    id_name = _id_name(replay)
    for i, c in enumerate(coords):
        extra = {} if replay.bin_m is None else {"readings": int(replay.anchor_readings[i])}
        features.append(_feature({"type": "Point", "coordinates": c}, kind="measurement",
                                 **{id_name: int(replay.anchor_ids[i])}, **extra,
                                 rssi_dbm=float(replay.rssi_dbm[i]),
                                 range_m=float(replay.range_m[i]),
                                 flight_distance_m=float(replay.flight_distance_m[i])))
    primary = _finite_rows(replay.primary.estimate_enu_m)
    if len(primary) >= 2:
        features.append(_feature({"type": "LineString",
                                  "coordinates": _lonlatalt(replay, primary)},
                                 kind="estimate_track", estimator=replay.primary.name))
    for t in replay.tracks:
        final = t.estimate_enu_m[-1]
        if np.isfinite(final).all():
            features.append(_feature({"type": "Point",
                                      "coordinates": _lonlatalt(replay, final)[0]},
                                     kind="final_estimate", estimator=t.name,
                                     primary=t.primary,
                                     predicted_error_m=_num(t.predicted_error_m[-1]),
                                     true_error_m=_num(t.true_error_m[-1])))
    if replay.truth_enu_m is not None:
        features.append(_feature({"type": "Point",
                                  "coordinates": _lonlatalt(replay, replay.truth_enu_m)[0]},
                                 kind="truth"))
    return {"type": "FeatureCollection", "features": features}


def _id_name(replay: Replay) -> str:
    """What an anchor's id is: a waypoint index, or the bin number of a binned log."""
    return "waypoint_index" if replay.bin_m is None else "bin_index"


def _num(value: float) -> float | None:
    return float(value) if math.isfinite(value) else None


def _coords_text(rows: list[list[float]]) -> str:
    return " ".join(f"{c[0]},{c[1]},{c[2]}" for c in rows)


def _placemark(parent: ET.Element, name: str, geometry: str, rows: list[list[float]],
               description: str = "") -> None:
    mark = ET.SubElement(parent, f"{{{KML_NS}}}Placemark")
    ET.SubElement(mark, f"{{{KML_NS}}}name").text = name
    if description:
        ET.SubElement(mark, f"{{{KML_NS}}}description").text = description
    geom = ET.SubElement(mark, f"{{{KML_NS}}}{geometry}")
    ET.SubElement(geom, f"{{{KML_NS}}}altitudeMode").text = "absolute"
    ET.SubElement(geom, f"{{{KML_NS}}}coordinates").text = _coords_text(rows)


def _result_placemark(doc: ET.Element, replay: Replay, result: Result) -> None:
    """The result: a point and its 95 % circle in one placemark named ``result``, the result's
    text as its description (no geometry before the first fix)."""
    mark = ET.SubElement(doc, f"{{{KML_NS}}}Placemark", id="result")
    ET.SubElement(mark, f"{{{KML_NS}}}name").text = "result"
    ET.SubElement(mark, f"{{{KML_NS}}}description").text = result_text(result)
    data = ET.SubElement(mark, f"{{{KML_NS}}}ExtendedData")
    for key, value in result.record().items():
        if key != "text":
            item = ET.SubElement(data, f"{{{KML_NS}}}Data", name=key)
            ET.SubElement(item, f"{{{KML_NS}}}value").text = "" if value is None else str(value)
    centre = replay.primary.estimate_enu_m[-1]
    if not np.isfinite(centre).all():
        return
    multi = ET.SubElement(mark, f"{{{KML_NS}}}MultiGeometry")
    point = ET.SubElement(multi, f"{{{KML_NS}}}Point")
    ET.SubElement(point, f"{{{KML_NS}}}altitudeMode").text = "absolute"
    ET.SubElement(point, f"{{{KML_NS}}}coordinates").text = _coords_text(
        _lonlatalt(replay, centre))
    ring = _circle_enu_m(replay, result)
    if ring is None:
        return
    polygon = ET.SubElement(multi, f"{{{KML_NS}}}Polygon")
    ET.SubElement(polygon, f"{{{KML_NS}}}altitudeMode").text = "absolute"
    boundary = ET.SubElement(ET.SubElement(polygon, f"{{{KML_NS}}}outerBoundaryIs"),
                             f"{{{KML_NS}}}LinearRing")
    ET.SubElement(boundary, f"{{{KML_NS}}}coordinates").text = _coords_text(
        _lonlatalt(replay, ring))


def kml(replay: Replay, result: Result) -> ET.ElementTree:
    """A KML document: the result placemark, then folders: trajectory, measurements,
    estimates, truth."""
    ET.register_namespace("", KML_NS)
    root = ET.Element(f"{{{KML_NS}}}kml")
    doc = ET.SubElement(root, f"{{{KML_NS}}}Document")
    ET.SubElement(doc, f"{{{KML_NS}}}name").text = replay.log.path.name
    _result_placemark(doc, replay, result)
    folders = {name: ET.SubElement(doc, f"{{{KML_NS}}}Folder")
               for name in ("trajectory", "measurements", "estimates", "truth")}
    for name, folder in folders.items():
        ET.SubElement(folder, f"{{{KML_NS}}}name").text = name
    _placemark(folders["trajectory"], "trajectory", "LineString",
               _lonlatalt(replay, replay.anchors_enu_m))
    coords = _lonlatalt(replay, replay.anchors_enu_m)
    label = "wp" if replay.bin_m is None else "bin"
    unit = replay.imported.get("rssi_unit", "dBm")
    for i, c in enumerate(coords):
        rssi = float(replay.rssi_dbm[i])
        _placemark(folders["measurements"], f"{label} {replay.anchor_ids[i]}: {rssi:.1f} {unit}",
                   "Point", [c], f"rssi_dbm={rssi} range_m={replay.range_m[i]:.1f}")
    for t in replay.tracks:
        final = t.estimate_enu_m[-1]
        if np.isfinite(final).all():
            _placemark(folders["estimates"], t.name, "Point", _lonlatalt(replay, final),
                       f"predicted_error_m={_num(t.predicted_error_m[-1])}")
    if replay.truth_enu_m is not None:
        _placemark(folders["truth"], "truth", "Point", _lonlatalt(replay, replay.truth_enu_m))
    return ET.ElementTree(root)


ESTIMATE_COLUMNS = ("measurement_index", "waypoint_index", "flight_distance_m", "strategy",
                    "reference", "primary", "fresh", "east_m", "north_m", "up_m", "lat_deg",
                    "lon_deg", "predicted_error_m", "true_error_m")
"""Columns of ``estimates.csv``; a binned log has ``bin_index`` for ``waypoint_index`` and
its ``measurement_index`` counts anchors."""
ANCHOR_COLUMNS = ("anchor_index", "bin_index", "readings", "east_m", "north_m", "up_m",
                  "rssi_dbm", "range_m", "flight_distance_m")


def write_measurements_csv(replay: Replay, path: Path) -> None:
    """One row per measurement (a reading of an imported log), the field log's columns."""
    names = [fl.name for fl in fields(Measurement)]
    with path.open("w", newline="", encoding="utf-8") as f:
        writer = csv.writer(f)
        writer.writerow(names)
        # getattr, not asdict: asdict deep-copies each record (2 s for 20,000 readings)
        writer.writerows([getattr(m, n) for n in names] for m in replay.log.measurements)


def write_estimates_csv(replay: Replay, path: Path) -> None:
    """One row per measurement x strategy x reference; empty cells where there is no value."""
    with path.open("w", newline="", encoding="utf-8") as f:
        writer = csv.writer(f)
        writer.writerow(["measurement_index", _id_name(replay), *ESTIMATE_COLUMNS[2:]])
        for t in replay.tracks:
            geo = enu_to_wgs84(np.nan_to_num(t.estimate_enu_m), replay.origin)
            for i, anchor_id in enumerate(replay.anchor_ids):
                e = t.estimate_enu_m[i]
                has = bool(np.isfinite(e).all())
                cells = [*(float(v) for v in e), float(geo[i, 0]), float(geo[i, 1])] if has \
                    else [""] * 5
                writer.writerow([i, int(anchor_id), float(replay.flight_distance_m[i]),
                                 t.strategy, t.reference, t.primary, bool(t.fresh[i]), *cells,
                                 _cell(t.predicted_error_m[i]), _cell(t.true_error_m[i])])


def write_anchors_csv(replay: Replay, path: Path) -> None:
    """A binned log's anchors, one row per bin (``ANCHOR_COLUMNS``; RSSI the bin's dB mean,
    range from the replay's eq. 1)."""
    with path.open("w", newline="", encoding="utf-8") as f:
        writer = csv.writer(f)
        writer.writerow(ANCHOR_COLUMNS)
        for i, p in enumerate(replay.anchors_enu_m):
            writer.writerow([i, int(replay.anchor_ids[i]), int(replay.anchor_readings[i]),
                             *(float(v) for v in p), float(replay.rssi_dbm[i]),
                             float(replay.range_m[i]), float(replay.flight_distance_m[i])])


def _cell(value: float) -> str | float:
    return float(value) if math.isfinite(value) else ""


def write_exports(replay: Replay, out_dir: Path, result: Result) -> dict[str, Path]:
    """Write ``flight.geojson`` and ``flight.kml`` (with ``result``, the replay's
    :func:`~companion.analysis.summary.replay_result`), ``measurements.csv`` and
    ``estimates.csv``, and for a binned log ``anchors.csv``."""
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = {"geojson": out_dir / "flight.geojson", "kml": out_dir / "flight.kml",
             "measurements": out_dir / "measurements.csv",
             "estimates": out_dir / "estimates.csv"}
    paths["geojson"].write_text(json.dumps(geojson(replay, result), indent=1), encoding="utf-8")
    tree = kml(replay, result)
    ET.indent(tree)
    tree.write(paths["kml"], encoding="utf-8", xml_declaration=True)
    write_measurements_csv(replay, paths["measurements"])
    write_estimates_csv(replay, paths["estimates"])
    if replay.bin_m is not None:
        paths["anchors"] = out_dir / "anchors.csv"
        write_anchors_csv(replay, paths["anchors"])
    return paths
