"""Field logs for the view and CoT tests, written by the real writer."""

from __future__ import annotations

from pathlib import Path

from companion.config import load_mission
from companion.fieldlog import Estimate, Event, FieldLogWriter, Measurement, VehicleStatus

ROOT = Path(__file__).resolve().parents[2]
ORIGIN = {"lat_deg": 35.7275, "lon_deg": -78.696, "alt_m": 100.0}


def header() -> dict:
    """A header as ``fly`` writes it, with the paper's mission."""
    return {"tool_version": "0.1.0", "started_utc": "2026-01-01T12:00:00.000+00:00",
            "mission": load_mission(ROOT / "missions" / "paper.yaml").model_dump(mode="json"),
            "origin": ORIGIN, "home": {**ORIGIN, "alt_m": 100.0}, "autopilot": "px4",
            "primary": {"strategy": "CUM", "reference": "DRL"}}


def measurement(i: int) -> Measurement:
    """Measurement ``i``: 30 m east per step at 20 m, one second apart."""
    return Measurement(waypoint_index=i, t_mono_s=10.0 + i, t_utc="2026-01-01T12:00:01.000Z",
                       lat_deg=35.7275, lon_deg=-78.696 + 3.3e-4 * i, alt_rel_m=20.0,
                       east_m=30.0 * i, north_m=0.0, up_m=20.0, rssi_dbm=-70.0 + i,
                       range_m=100.0, samples=4, flight_distance_m=30.0 * i)


def vehicle(i: int) -> VehicleStatus:
    """Vehicle record ``i``: half a second apart, 5 m north each, heading 010 at 10 m/s."""
    return VehicleStatus(t_mono_s=10.0 + 0.5 * i, t_utc="2026-01-01T12:00:01.000Z",
                         lat_deg=35.7275 + 4.5e-5 * i, lon_deg=-78.696, alt_rel_m=20.0,
                         east_m=0.0, north_m=5.0 * i, up_m=20.0, heading_deg=10.0,
                         ground_speed_m_s=10.0, battery_pct=87.0 - i, link="ok",
                         flight_mode="MISSION")


def estimate(i: int, *, primary: bool = True, strategy: str = "CUM",
             radius_m: float | None = 12.5) -> Estimate:
    """An estimate after measurement ``i`` with an east-elongated covariance."""
    return Estimate(measurement_index=i, strategy=strategy, reference="DRL", primary=primary,
                    ok=True, held=False, no_fix=None, east_m=140.0 + i, north_m=150.0,
                    up_m=0.0, lat_deg=35.72885, lon_deg=-78.69435, predicted_error_m=5.0,
                    radius95_m=radius_m, covariance_m2=[[16.0, 0.0], [0.0, 4.0]],
                    predicted_by="posterior", crlb_m=1.5)


def write_log(path: Path, measurements: int) -> FieldLogWriter:
    """A log with a connected event and ``measurements`` measurements, each followed by a
    primary and one other estimate; returned open for more."""
    writer = FieldLogWriter(path, header())
    writer.write(Event(name="connected", t_mono_s=9.0, t_utc="x", detail={}))
    for i in range(measurements):
        writer.write(measurement(i))
        writer.write_all([estimate(i), estimate(i, primary=False, strategy="ML")])
    return writer
