"""Other tools' CSVs: the usual column names, ';' with decimal commas, and what was read said."""

from __future__ import annotations

import csv
from pathlib import Path

import pytest

from companion.analysis.importers import import_log
from companion.analysis.readings_csv import read_readings_csv
from companion.analysis.synthetic import SyntheticFlight, write_flight_csv
from companion.cli import main
from companion.csv_table import read_csv_table
from companion.errors import FieldLogError

RENAMED = {"time": "Timestamp", "lat": "Latitude", "lon": "Longitude", "alt": "Altitude",
           "rssi_db": "rssi_db", "quality": "Quality"}


@pytest.fixture(scope="module")
def flight(tmp_path_factory: pytest.TempPathFactory) -> SyntheticFlight:
    return write_flight_csv(tmp_path_factory.mktemp("csv") / "flight.csv", seed=3,
                            width_m=120.0, height_m=90.0)


def _european(flight: SyntheticFlight, path: Path) -> Path:
    """The same rows as a European spreadsheet writes them: ';' between cells, decimal
    commas, other column names."""
    with flight.path.open() as f:
        rows = list(csv.reader(f))
    with path.open("w", newline="") as f:
        out = csv.writer(f, delimiter=";")
        out.writerow([RENAMED[h] for h in rows[0]])
        out.writerows([[cell.replace(".", ",") for cell in row] for row in rows[1:]])
    return path


def test_semicolons_decimal_commas_and_other_names_read_the_same(
        flight: SyntheticFlight, tmp_path: Path) -> None:
    plain = import_log(flight.path, None, None)
    european = import_log(_european(flight, tmp_path / "eu.csv"), None, None)
    assert [repr(m) for m in european.measurements] == [repr(m) for m in plain.measurements]
    said = european.header["import"]["read_as"]
    assert said == ("columns time=Timestamp, lat=Latitude, lon=Longitude, alt=Altitude, "
                    "rssi_db=rssi_db, quality=Quality; semicolon-separated")
    assert plain.header["import"]["read_as"].endswith("; comma-separated")


@pytest.mark.parametrize(("header", "ours"), [
    ("timestamp,latitude,longitude,altitude,RSSI", "rssi_dbm=RSSI"),
    ("time_s\tlat_deg\tlng\talt_m\trssi", "rssi_dbm=rssi"),
])
def test_the_usual_names_are_found(tmp_path: Path, header: str, ours: str) -> None:
    delimiter = "\t" if "\t" in header else ","
    path = tmp_path / "a.csv"
    path.write_text(header + "\n" + delimiter.join(["1", "35.7", "-78.6", "20", "-60"]) + "\n")
    table = read_csv_table(path)
    used = {w: table.column(w) for w in ("time", "lat", "lon", "alt", "rssi_dbm")}
    assert None not in used.values()
    assert ours in table.describe({k: v for k, v in used.items() if v})


def test_a_nul_byte_is_one_error_line_naming_the_cell(tmp_path: Path) -> None:
    path = tmp_path / "nul.csv"
    path.write_bytes(b"time,lat,lon,alt,rssi_dbm\n1,2\x00,3,4,5\n")
    with pytest.raises(FieldLogError, match=r"line 2: lat '2\\x00' is not a number"):
        read_readings_csv(path)


def test_rows_without_a_position_are_counted_alike_in_console_and_report(
        flight: SyntheticFlight, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    with flight.path.open() as f:
        rows = list(csv.reader(f))
    for row in rows[5:12]:  # seven rows lose their latitude
        row[rows[0].index("lat")] = ""
    damaged = tmp_path / "gaps.csv"
    with damaged.open("w", newline="") as f:
        csv.writer(f).writerows(rows)
    assert main(["analyze", str(damaged), "--out", str(tmp_path / "out"), "-q"]) == 0
    said = f"{len(rows) - 1} rows ("
    console = capsys.readouterr().out
    report = (tmp_path / "out" / "report.html").read_text()
    for text in (console, report):
        assert said in text
        assert "7 without a time or position skipped" in text
