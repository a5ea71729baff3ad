"""Field logs from other tools' logs: the adapter for a CSV of readings, PX4 ULog (pyulog) and
ArduPilot telemetry/DataFlash logs (pymavlink), the last two joined by time with an RSSI CSV.

Every importer returns a :class:`~companion.fieldlog.FieldLog` whose header carries the mission
(path loss and localization settings come from it; for a CSV without one, the mission its track
implies, :mod:`~companion.analysis.readings_csv`), ``sampling: continuous`` (the analysis bins
the readings by travel) and an ``import`` record (rows, lost, below quality, RSSI unit, whether
the channel is the mission's or to be fitted). Its measurements are the usable readings, with
WGS84 and ENU positions about ``origin``, the RSSI (dBm, or uncalibrated dB) and the range of
eq. (1) inverted (metres; NaN when the channel is to be fitted). The truth is unknown
(``true_range_m`` null), so analysis scores the predicted error. Rows logged on the ground
before take-off and after landing (:mod:`~companion.analysis.ground_rows`) are left out and
counted. ``flight_distance_m`` is the travel from the first airborne row (metres, horizontal:
:class:`~companion.localization.binning.Odometer`).

Altitudes: the autopilot logs' altitudes, and ``alt`` of a readings CSV with a mission, are
metres AMSL on the datum of ``origin.alt_m``. Times: seconds; the RSSI CSV's ``time`` must be
on the autopilot log's clock: seconds since boot for ULog and DataFlash ``.bin``
(``TimeUS / 1e6``), Unix seconds for a ``.tlog`` (the time the ground station received each
message).
"""

from __future__ import annotations

import contextlib
import gc
import io
import logging
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from companion.analysis.ground_rows import ground_rows
from companion.analysis.readings_csv import read_readings_csv, track_mission
from companion.config import Mission
from companion.csv_table import read_csv_table
from companion.errors import ConfigError, FieldLogError
from companion.fieldlog import SCHEMA_VERSION, FieldLog, Measurement
from companion.geo import GeoOrigin, wgs84_to_enu
from companion.localization.binning import travel_m

log = logging.getLogger(__name__)

FloatArray = npt.NDArray[np.float64]

def _read_columns(path: Path, wanted: tuple[str, ...]) -> tuple[dict[str, FloatArray], str]:
    """Numeric columns of a CSV by our name (:mod:`~companion.csv_table`), and what
    was read; rows with a cell that is not a number are skipped and logged."""
    table = read_csv_table(path)
    columns: dict[str, str] = {}
    for want in wanted:
        found = table.column(want)
        if found is None:
            raise FieldLogError(f"{path}: no column {want!r} (columns: "
                                f"{', '.join(table.header)})")
        columns[want] = found
    index = {h: i for i, h in enumerate(table.header)}
    values: dict[str, list[float]] = {w: [] for w in wanted}
    skipped = 0
    for row in table.rows:
        try:
            parsed = {w: table.number(row[index[c]]) for w, c in columns.items()}
        except (IndexError, ValueError):
            skipped += 1
            continue
        for w, v in parsed.items():
            values[w].append(v)
    if skipped:
        log.warning("%s: %d rows with a non-numeric cell skipped", path, skipped)
    return {w: np.asarray(v, dtype=float) for w, v in values.items()}, table.describe(columns)


def _header(mission: Mission, origin: GeoOrigin, source: str,
            imported: dict[str, Any]) -> dict[str, Any]:
    return {"schema_version": SCHEMA_VERSION, "tool_version": "import", "source": source,
            "mission": mission.model_dump(mode="json"),
            "origin": {"lat_deg": origin.lat_deg, "lon_deg": origin.lon_deg,
                       "alt_m": origin.alt_m},
            "primary": {"strategy": mission.localization.strategy,
                        "reference": mission.localization.reference},
            "sampling": "continuous", "import": imported}


def readings_log(path: Path, mission: Mission, origin: GeoOrigin, time_s: FloatArray,
                 lat_deg: FloatArray, lon_deg: FloatArray, alt_m: FloatArray,
                 rssi_dbm: FloatArray, source: str, *, quality: FloatArray | None = None,
                 min_quality: float | None = None, rssi_unit: str = "dBm",
                 channel: str = "mission", read_as: str = "", unplaced: int = 0) -> FieldLog:
    """A FieldLog of readings at WGS84 positions (altitude AMSL, metres), RSSI in dBm (or
    uncalibrated dB, ``rssi_unit``), one measurement per usable reading.

    Rows on the ground (before take-off, after landing), rows below ``min_quality`` (or
    without a quality when there is a gate) and lost readings (NaN RSSI) are left out and
    counted in the header's ``import`` record, each row once, in that order; ``channel`` is
    ``mission`` (ranges from the mission's eq. 1) or ``fit`` (ranges left NaN: the analysis
    fits the channel). The header's ``sampling: continuous`` makes the analysis bin the
    readings by travel; ``read_as`` says which CSV columns and delimiter were read, ``unplaced``
    how many of its rows were skipped for an empty time or position.
    """
    # as the live loop: east, north on the origin's level; up is the height above the origin
    enu = wgs84_to_enu(lat_deg, lon_deg, np.full_like(alt_m, origin.alt_m), origin).reshape(-1, 3)
    enu[:, 2] = alt_m - origin.alt_m
    ground = ground_rows(alt_m)
    flown = np.zeros(len(enu))
    flown[~ground] = travel_m(enu[~ground])
    lost = ~np.isfinite(rssi_dbm) & ~ground
    below = np.zeros(len(rssi_dbm), dtype=bool)
    if min_quality is not None and quality is not None:
        below = ~(quality >= min_quality) & ~ground  # NaN quality fails the gate
    keep = ~lost & ~below & ~ground
    if ground.any():
        log.info("%s: %d rows on the ground (before take-off, after landing) dropped", path,
                 int(np.sum(ground)))
    if lost.any():
        log.info("%s: %d lost readings (no RSSI) skipped", path, int(np.sum(lost)))
    if below.any():
        log.info("%s: %d readings below quality %g dropped", path, int(np.sum(below)),
                 min_quality)
    ranges = (mission.radio.channel().distance_m(rssi_dbm) if channel == "mission"
              else np.full(len(rssi_dbm), np.nan))
    measurements = [
        Measurement(waypoint_index=int(i), t_mono_s=float(time_s[i]), t_utc="",
                    lat_deg=float(lat_deg[i]), lon_deg=float(lon_deg[i]),
                    alt_rel_m=float(alt_m[i] - origin.alt_m), east_m=float(enu[i, 0]),
                    north_m=float(enu[i, 1]), up_m=float(enu[i, 2]),
                    rssi_dbm=float(rssi_dbm[i]), range_m=float(ranges[i]), samples=1,
                    flight_distance_m=float(flown[i]))
        for i in np.flatnonzero(keep)]
    imported = {"rows": len(rssi_dbm) + unplaced, "unplaced": unplaced,
                "on_ground": int(np.sum(ground)), "lost": int(np.sum(lost & ~below)),
                "below_quality": int(np.sum(below)), "min_quality": min_quality,
                "rssi_unit": rssi_unit, "channel": channel, "read_as": read_as}
    return FieldLog(path, _header(mission, origin, source, imported), measurements, [], [], 0,
                    ())


def import_readings_csv(path: Path, mission: Mission | None, origin: GeoOrigin | None,
                        min_quality: float | None = None) -> FieldLog:
    """A readings CSV (:func:`~companion.analysis.readings_csv.read_readings_csv`), one
    reading per row. With ``mission`` (and its ``origin``) its frame and path loss are used
    (the channel is fitted all the same when the RSSI is uncalibrated, ``rssi_db``); without,
    the frame, area and altitude datum come from the track
    (:func:`~companion.analysis.readings_csv.track_mission`) and the channel is fitted.
    ``min_quality`` (else the mission's ``radio.min_quality``) drops rows below it."""
    table = read_readings_csv(path)
    derived = mission is None or origin is None
    if mission is None or origin is None:
        mission, origin = track_mission(table, path.stem)
    gate = min_quality if min_quality is not None else mission.radio.min_quality
    if gate is not None and table.quality is None:
        raise FieldLogError(f"{path}: no quality column for the quality gate "
                            f"{gate:g} (columns: {', '.join(table.columns)}); add one or "
                            f"leave out --min-quality and radio.min_quality")
    channel = "fit" if derived or table.rssi_unit == "dB" else "mission"
    return readings_log(path, mission, origin, table.time_s, table.lat_deg, table.lon_deg,
                        table.alt_m, table.rssi, "csv", quality=table.quality,
                        min_quality=gate, rssi_unit=table.rssi_unit, channel=channel,
                        read_as=table.read_as, unplaced=table.unplaced)


Track = tuple[FloatArray, FloatArray, FloatArray, FloatArray]
"""Positions over time: time_s, lat_deg, lon_deg, alt_m (AMSL)."""


ULOG_POSITION_FIELDS = {"vehicle_global_position": ("lat", "lon", "alt"),
                        "sensor_gps": ("latitude_deg", "longitude_deg", "altitude_msl_m")}
"""The ULog topics read for positions, in order of preference, and their lat, lon, alt
fields (degrees WGS84, metres AMSL)."""


def ulog_track(path: Path) -> Track:
    """Positions of a PX4 ULog: ``vehicle_global_position`` (or ``sensor_gps``)."""
    from pyulog import ULog

    said = io.StringIO()  # pyulog prints its corruption notes: logged once, not printed
    try:
        with path.open("rb") as f, contextlib.redirect_stdout(said):
            ulog = ULog(f, ["vehicle_global_position", "sensor_gps"])
    except OSError as e:
        raise FieldLogError(f"{path}: cannot read ({e.strerror})") from None
    except Exception as e:  # pyulog raises whatever a damaged byte provokes
        raise FieldLogError(f"{path}: not a readable ULog ({_reason(e)})") from None
    if said.getvalue().strip():
        log.warning("%s: %s", path, " ".join(dict.fromkeys(said.getvalue().split("\n"))).strip())
    by_name = {d.name: d.data for d in ulog.data_list}
    for topic, fields in ULOG_POSITION_FIELDS.items():
        if topic in by_name:
            d = by_name[topic]
            missing = [f for f in ("timestamp", *fields) if f not in d]
            if missing:
                raise FieldLogError(f"{path}: {topic} has no {', '.join(missing)} field "
                                    f"(a damaged or unusual ULog)")
            with np.errstate(invalid="ignore", over="ignore"):  # a damaged field's type
                t = np.asarray(d["timestamp"], dtype=np.float64) / 1e6
                lat, lon, alt = (np.asarray(d[f], dtype=np.float64) for f in fields)
            good = np.isfinite(t) & np.isfinite(lat) & np.isfinite(lon) & np.isfinite(alt)
            if not good.any():
                raise FieldLogError(f"{path}: {topic} has no finite position (a damaged ULog)")
            return t[good], lat[good], lon[good], alt[good]
    raise FieldLogError(f"{path}: no vehicle_global_position or sensor_gps messages")


def mavlink_track(path: Path) -> Track:
    """Positions of an ArduPilot log: GLOBAL_POSITION_INT of a ``.tlog`` (Unix seconds) or
    POS of a DataFlash ``.bin`` (seconds since boot)."""
    from pymavlink import mavutil

    dataflash = path.suffix.lower() == ".bin"
    failure = None
    with warnings.catch_warnings():
        # a DataFlash header pymavlink fails on leaves its file open: not ours to report
        warnings.simplefilter("ignore", ResourceWarning)
        try:
            conn = mavutil.mavlink_connection(str(path), robust_parsing=True)
        except OSError as e:
            failure = f"cannot read ({e.strerror})"
        except Exception as e:  # a damaged DataFlash header fails in pymavlink
            failure = f"not a readable log ({_reason(e)})"
        if failure is not None:
            gc.collect()  # its reader is in a reference cycle: close its file here, silently
    if failure is not None:
        raise FieldLogError(f"{path}: {failure}")
    rows: list[tuple[float, float, float, float]] = []
    try:
        while (msg := conn.recv_match(type="POS" if dataflash else "GLOBAL_POSITION_INT")):
            if dataflash:
                rows.append((msg.TimeUS / 1e6, msg.Lat, msg.Lng, msg.Alt))
            else:
                rows.append((msg._timestamp, msg.lat / 1e7, msg.lon / 1e7, msg.alt / 1e3))
    except Exception as e:  # the rows read so far are kept
        if not rows:
            raise FieldLogError(f"{path}: not a readable log ({_reason(e)})") from None
    finally:
        conn.close()
    if not rows:
        raise FieldLogError(f"{path}: no {'POS' if dataflash else 'GLOBAL_POSITION_INT'} "
                            f"messages")
    a = np.asarray(rows, dtype=float)
    return a[:, 0], a[:, 1], a[:, 2], a[:, 3]


def _reason(error: Exception) -> str:
    """A third-party parser's exception as one short phrase."""
    text = str(error)
    return f"{type(error).__name__}: {text[:120]}" if text else type(error).__name__


TRACK_READERS: dict[str, Callable[[Path], Track]] = {
    ".ulg": ulog_track, ".tlog": mavlink_track, ".bin": mavlink_track}
"""Autopilot log readers by file suffix."""


def join_rssi(path: Path, track: Track, rssi_csv: Path, mission: Mission,
              origin: GeoOrigin) -> FieldLog:
    """Readings of ``rssi_csv`` (columns ``time, rssi_dbm``) placed at the track's position at
    their time (linear interpolation); readings outside the track's time span are dropped."""
    t, lat, lon, alt = track
    order = np.argsort(t, kind="stable")
    t, lat, lon, alt = t[order], lat[order], lon[order], alt[order]
    c, read_as = _read_columns(rssi_csv, ("time", "rssi_dbm"))
    inside = (c["time"] >= t[0]) & (c["time"] <= t[-1])
    if not inside.any():
        raise FieldLogError(f"{rssi_csv}: no RSSI time within {path}'s positions "
                            f"({t[0]:.1f} to {t[-1]:.1f} s); check the clocks")
    if not inside.all():
        log.warning("%s: %d readings outside the position track dropped", rssi_csv,
                    int(np.sum(~inside)))
    rt = c["time"][inside]
    return readings_log(path, mission, origin, rt, np.interp(rt, t, lat),
                        np.interp(rt, t, lon), np.interp(rt, t, alt), c["rssi_dbm"][inside],
                        path.suffix.lower().lstrip("."), read_as=f"{rssi_csv.name}: {read_as}")


def import_log(path: Path, mission: Mission | None, origin: GeoOrigin | None,
               rssi_csv: Path | None = None, min_quality: float | None = None) -> FieldLog:
    """A readings CSV (``mission`` optional), or an autopilot log (``.ulg``, ``.tlog``,
    ``.bin``) with ``rssi_csv`` and ``mission``."""
    suffix = path.suffix.lower()
    if suffix == ".csv":
        return import_readings_csv(path, mission, origin, min_quality)
    reader = TRACK_READERS.get(suffix)
    if reader is None:
        raise FieldLogError(f"{path}: unknown log type {suffix!r} (.jsonl, .csv, "
                            f"{', '.join(TRACK_READERS)})")
    if rssi_csv is None:
        raise FieldLogError(f"{path}: an autopilot log needs --rssi RSSI.csv (time, rssi_dbm)")
    if mission is None or origin is None:
        raise ConfigError("--mission", f"{path}: an autopilot log needs the mission file it "
                                       f"was flown with")
    if not path.is_file():
        raise FieldLogError(f"{path}: cannot read (No such file or directory)")
    return join_rssi(path, reader(path), rssi_csv, mission, origin)
