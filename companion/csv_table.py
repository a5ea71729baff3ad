"""A CSV another tool wrote: its delimiter (``,``, ``;`` or tab, from the header line), its
columns matched to ours by the usual names (any case), and its numbers, decimal commas
included where ``;`` separates the cells. What was used is kept, so the analysis can say so.

Column names (``COLUMN_ALIASES``): ``time`` seconds (``time``, ``time_s``, ``t_s``,
``timestamp``, ``timestamp_s``); ``lat``/``lon`` WGS84 degrees (``lat``, ``lat_deg``,
``latitude``; ``lon``, ``lon_deg``, ``lng``, ``longitude``); ``alt`` metres (``alt``,
``alt_m``, ``altitude``, ``altitude_m``); ``rssi_dbm`` calibrated dBm (``rssi_dbm``, and a bare
``rssi``: decision, field loggers mostly write dBm under that name, and the note says how to
mean otherwise); ``rssi_db`` uncalibrated dB; ``quality``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from companion.errors import FieldLogError

COLUMN_ALIASES: dict[str, tuple[str, ...]] = {
    "time": ("time", "time_s", "t_s", "timestamp", "timestamp_s"),
    "lat": ("lat", "lat_deg", "latitude"),
    "lon": ("lon", "lon_deg", "lng", "longitude"),
    "alt": ("alt", "alt_m", "altitude", "altitude_m"),
    "rssi_dbm": ("rssi_dbm", "rssi"),
    "rssi_db": ("rssi_db",),
    "quality": ("quality",),
}
DELIMITERS = (",", ";", "\t")


@dataclass(frozen=True)
class CsvTable:
    """A CSV's header, its rows of cells and the delimiter found."""

    path: Path
    header: list[str]
    rows: list[list[str]]
    delimiter: str

    def column(self, want: str) -> str | None:
        """The header name of our column ``want`` (a key of ``COLUMN_ALIASES``), or None."""
        names = {h.strip().lower(): h for h in self.header}
        return next((names[a] for a in COLUMN_ALIASES[want] if a in names), None)

    def number(self, cell: str) -> float:
        """A cell as a number (ValueError if it is not one); a decimal comma is read where
        the cells are separated by ``;``."""
        text = cell.strip()
        if self.delimiter != "," and "," in text and "." not in text:
            text = text.replace(",", ".")
        return float(text)

    def describe(self, used: dict[str, str]) -> str:
        """What was read: ``time=timestamp, rssi_dbm=RSSI, ...`` and the delimiter."""
        columns = ", ".join(f"{ours}={theirs}" for ours, theirs in used.items())
        name = {",": "comma", ";": "semicolon", "\t": "tab"}[self.delimiter]
        return f"columns {columns}; {name}-separated"


def read_csv_table(path: Path) -> CsvTable:
    """Read ``path`` as a CSV whose first line names the columns; FieldLogError when it cannot
    be read, is not UTF-8 text, or has no row after the header."""
    import csv

    try:
        text = path.read_text(encoding="utf-8-sig")
    except OSError as e:
        raise FieldLogError(f"{path}: cannot read ({e.strerror})") from None
    except UnicodeDecodeError:
        raise FieldLogError(f"{path}: not a text CSV (save it as UTF-8 text)") from None
    first = text.split("\n", 1)[0]
    delimiter = max(DELIMITERS, key=first.count)
    try:
        reader = csv.reader(text.splitlines(), delimiter=delimiter)
        header = next(reader, None)
        rows = [row for row in reader if any(cell.strip() for cell in row)]
    except csv.Error as e:
        raise FieldLogError(f"{path}: not a readable CSV ({e})") from None
    if not header or not rows:
        raise FieldLogError(f"{path}: no rows (expected a header line naming the columns and "
                            f"one row per reading)")
    return CsvTable(path, header, rows, delimiter)
