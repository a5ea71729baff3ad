"""A CSV of readings (one row per reading) read into columns, and the mission its track implies
when no mission file is given.

Columns (names case-insensitive; aliases and delimiters in
:mod:`~companion.csv_table`): ``time`` (seconds), ``lat``, ``lon`` (WGS84 degrees),
``alt`` (metres, any datum: AMSL or above takeoff), one of ``rssi_dbm`` (calibrated, dBm) or
``rssi_db`` (uncalibrated dB: an unknown receiver offset), and optionally ``quality`` (the
receiver's detection quality, higher is better). An empty RSSI cell is a lost reading; a row
with an empty time or position is skipped (counted where the analysis states the rows); any
other cell that is not a number is an error naming its line and column.

Without a mission (:func:`track_mission`) the ENU frame has its origin at the south-west corner
of the track's bounding rectangle (east, north of every reading >= 0), the survey area is that
rectangle, and up is metres above takeoff: the median altitude of the first second of rows
(the log must start on the ground; else give ``--mission``). The emitter may lie outside the
area flown, so the estimators are not held inside it (``localization.area_constraint`` off).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt

from companion.config import Mission, parse_mission
from companion.csv_table import read_csv_table
from companion.errors import FieldLogError
from companion.geo import GeoOrigin, enu_to_wgs84, wgs84_to_enu

FloatArray = npt.NDArray[np.float64]

COLUMNS_HINT = "time, lat, lon, alt, rssi_dbm or rssi_db[, quality]"
TAKEOFF_S = 1.0
"""Rows within this many seconds of the first give the takeoff altitude (their median)."""


@dataclass(frozen=True)
class ReadingsTable:
    """A readings CSV as columns (N,): seconds, degrees, metres, RSSI in ``rssi_unit``
    (``dBm`` or ``dB``; NaN = lost), quality (None without the column); ``columns`` as
    written in the file."""

    time_s: FloatArray
    lat_deg: FloatArray
    lon_deg: FloatArray
    alt_m: FloatArray
    rssi: FloatArray
    rssi_unit: str
    quality: FloatArray | None
    columns: tuple[str, ...]
    read_as: str = ""
    """What was read, as :meth:`CsvTable.describe` says it."""
    unplaced: int = 0
    """Rows skipped for an empty time or position (not in the columns)."""


def read_readings_csv(path: Path) -> ReadingsTable:
    """Read and check the columns (see the module docstring); FieldLogError naming the line
    and column of the first bad value."""
    csv_table = read_csv_table(path)
    header, rows = csv_table.header, csv_table.rows
    index = {h: i for i, h in enumerate(header)}
    found: dict[str, str] = {}
    for want in ("time", "lat", "lon", "alt"):
        col = csv_table.column(want)
        if col is None:
            raise FieldLogError(f"{path}: no column {want!r} (columns: {', '.join(header)}); "
                                f"name the columns {COLUMNS_HINT}")
        found[want] = col
    dbm, db = csv_table.column("rssi_dbm"), csv_table.column("rssi_db")
    if dbm is None and db is None:
        raise FieldLogError(f"{path}: no column 'rssi_dbm' or 'rssi_db' (columns: "
                            f"{', '.join(header)}); name the RSSI column rssi_dbm (calibrated "
                            f"dBm) or rssi_db (uncalibrated dB)")
    if dbm is not None and db is not None:
        raise FieldLogError(f"{path}: both {dbm!r} (dBm) and {db!r} (uncalibrated dB) "
                            f"columns; keep one")
    found["rssi"] = dbm or db or ""
    quality_col = csv_table.column("quality")
    if quality_col is not None:
        found["quality"] = quality_col
    values = {k: np.full(len(rows), np.nan) for k in found}
    for line, row in enumerate(rows, start=2):
        for key, col in found.items():
            i = index[col]
            cell = row[i].strip() if i < len(row) else ""
            if not cell:
                continue
            try:
                values[key][line - 2] = csv_table.number(cell)
            except ValueError:
                raise FieldLogError(f"{path}: line {line}: {col} {cell!r} is not a number "
                                    f"(leave the cell empty for a lost reading)") from None
    placed = np.isfinite(values["time"]) & np.isfinite(values["lat"]) & np.isfinite(
        values["lon"]) & np.isfinite(values["alt"])
    v = {k: a[placed] for k, a in values.items()}
    if len(v["time"]) == 0:
        raise FieldLogError(f"{path}: no row has a time and a position ({COLUMNS_HINT})")
    _check_range(path, rows, placed, v["lat"], found["lat"], 90.0)
    _check_range(path, rows, placed, v["lon"], found["lon"], 180.0)
    back = np.flatnonzero(np.diff(v["time"]) < 0)
    if len(back):
        line = int(np.flatnonzero(placed)[back[0] + 1]) + 2
        raise FieldLogError(f"{path}: line {line}: {found['time']} goes back from "
                            f"{v['time'][back[0]]:g} to {v['time'][back[0] + 1]:g} s "
                            f"(sort the rows by time)")
    used = {("rssi_dbm" if dbm is not None else "rssi_db") if k == "rssi" else k: c
            for k, c in found.items()}
    return ReadingsTable(v["time"], v["lat"], v["lon"], v["alt"], v["rssi"],
                         "dBm" if dbm is not None else "dB", v.get("quality"), tuple(header),
                         csv_table.describe(used), int(np.sum(~placed)))


def _check_range(path: Path, rows: list[list[str]], placed: npt.NDArray[np.bool_],
                 values: FloatArray, column: str, limit: float) -> None:
    bad = np.flatnonzero(np.abs(values) > limit)
    if len(bad):
        line = int(np.flatnonzero(placed)[bad[0]]) + 2
        raise FieldLogError(f"{path}: line {line}: {column} {values[bad[0]]:g} is outside "
                            f"-{limit:g}..{limit:g} (WGS84 degrees expected; divide 1e-7 "
                            f"degree integers by 1e7)")


def track_mission(table: ReadingsTable, name: str) -> tuple[Mission, GeoOrigin]:
    """The mission a track implies (module docstring): origin at the south-west corner of the
    track's bounding rectangle (ENU about the first reading), the rectangle as the survey,
    altitudes above takeoff, no area constraint, ML-CH (channel unknown) as the primary
    estimator."""
    first = table.time_s <= table.time_s[0] + TAKEOFF_S
    takeoff_m = float(np.median(table.alt_m[first]))
    start = GeoOrigin(lat_deg=float(table.lat_deg[0]), lon_deg=float(table.lon_deg[0]),
                      alt_m=takeoff_m)
    enu = wgs84_to_enu(table.lat_deg, table.lon_deg, np.full_like(table.alt_m, takeoff_m),
                       start).reshape(-1, 3)
    lat, lon, _ = enu_to_wgs84([enu[:, 0].min(), enu[:, 1].min(), 0.0], start)
    origin = GeoOrigin(lat_deg=float(lat), lon_deg=float(lon), alt_m=takeoff_m)
    width = max(float(np.ptp(enu[:, 0])), 1.0)
    height = max(float(np.ptp(enu[:, 1])), 1.0)
    up = float(np.median(table.alt_m - takeoff_m))
    mission = parse_mission({
        "name": name,
        "origin": {"lat_deg": origin.lat_deg, "lon_deg": origin.lon_deg, "alt_m": takeoff_m},
        "survey": {"width_m": math.ceil(width), "height_m": math.ceil(height)},
        "flight": {"altitude_m": min(max(up, 1.0), 500.0)},
        "radio": {"shadowing_sigma_db": 0.0},
        "localization": {"strategy": "ML-CH", "area_constraint": False},
    }, f"{name}: the mission derived from the track")
    return mission, origin
