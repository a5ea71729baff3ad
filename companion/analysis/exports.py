"""Exports of a replayed flight: GeoJSON and KML (trajectory, measurements with RSSI, final
estimates, the primary estimate over time, truth) and CSV of measurements and estimates.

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

KML_NS = "http://www.opengis.net/kml/2.2"


def _lonlatalt(replay: Replay, enu_m: FloatArray) -> list[list[float]]:
    """ENU metres (N, 3) to rounded ``[lon_deg, lat_deg, alt_m]`` rows."""
    geo = enu_to_wgs84(enu_m, replay.origin).reshape(-1, 3)
    return [[round(float(g[1]), 8), round(float(g[0]), 8), round(float(g[2]), 2)] for g in geo]


def _finite_rows(enu_m: FloatArray) -> FloatArray:
    return enu_m[np.isfinite(enu_m).all(axis=1)]


def _feature(geometry: dict[str, Any], **properties: Any) -> dict[str, Any]:
    return {"type": "Feature", "geometry": geometry, "properties": properties}


def geojson(replay: Replay) -> dict[str, Any]:
    """A GeoJSON FeatureCollection of the flight (``properties.kind`` names each feature)."""
    features = [_feature({"type": "LineString",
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


def kml(replay: Replay) -> ET.ElementTree:
    """A KML document with folders: trajectory, measurements, estimates, truth."""
    ET.register_namespace("", KML_NS)
    root = ET.Element(f"{{{KML_NS}}}kml")
    doc = ET.SubElement(root, f"{{{KML_NS}}}Document")
    ET.SubElement(doc, f"{{{KML_NS}}}name").text = replay.log.path.name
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


def write_exports(replay: Replay, out_dir: Path) -> dict[str, Path]:
    """Write ``flight.geojson``, ``flight.kml``, ``measurements.csv`` and ``estimates.csv``,
    and for a binned log ``anchors.csv``."""
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = {"geojson": out_dir / "flight.geojson", "kml": out_dir / "flight.kml",
             "measurements": out_dir / "measurements.csv",
             "estimates": out_dir / "estimates.csv"}
    paths["geojson"].write_text(json.dumps(geojson(replay), indent=1), encoding="utf-8")
    tree = kml(replay)
    ET.indent(tree)
    tree.write(paths["kml"], encoding="utf-8", xml_declaration=True)
    write_measurements_csv(replay, paths["measurements"])
    write_estimates_csv(replay, paths["estimates"])
    if replay.bin_m is not None:
        paths["anchors"] = out_dir / "anchors.csv"
        write_anchors_csv(replay, paths["anchors"])
    return paths
