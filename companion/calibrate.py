"""Fit the channel model of eq. (1) to readings at known distances (``companion calibrate``).

With x = log10(d / d0), eq. (1) is a line in x: RSSI = (Ptx - PL0) - 10 alpha x + X_sigma, so
ordinary least squares gives the intercept A = Ptx - PL0 and the slope -10 alpha, and the
residuals give sigma. Intervals are two-sided at ``confidence``: Student's t with n - 2 degrees
of freedom for A and the slope, chi-square for sigma (Draper & Smith, *Applied Regression
Analysis*, 3rd ed., sections 1.4 and 2.6).

Readings of an uncalibrated receiver are in dBFS: there PL0 and the dBFS -> dBm offset C are
confounded (only A - C is seen), so a reference PL0 (free space at d0, or a measured one) is
needed, and then C = Ptx - PL0_ref - A_dBFS. Read at several receiver gains (a ``gain_db``
column, as ``companion radio measure --append`` writes it), each gain g has its own offset:
the readings share the slope and each gain its own intercept A_g (one least-squares fit, an
indicator column per gain), C_g = Ptx - PL0_ref - A_g, written as the drivers'
``calibration_db`` mapping gain_db -> offset_db (``radio.iq_power.Calibration``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import yaml
from scipy import stats

from companion.csv_table import read_csv_table
from companion.errors import ConfigError
from companion.fieldlog import read_field_log

Interval = tuple[float, float]


@dataclass(frozen=True, kw_only=True)
class PathLossFit:
    """The fitted eq. (1): PL0 (dB at ``d0_m``), exponent, shadowing sigma (dB), and the
    dBFS -> dBm offset (dB) when the readings were dBFS and a reference PL0 was given, one per
    receiver gain (``calibration_db``: gain_db -> offset_db; the key None for readings of
    unknown gain). Each ``*_ci`` is the interval at ``confidence``; ``pl0_ci`` is None when
    PL0 was the reference."""

    tx_power_dbm: float
    d0_m: float
    pl0_db: float
    pl0_ci: Interval | None
    exponent: float
    exponent_ci: Interval
    sigma_db: float
    sigma_ci: Interval
    calibration_db: dict[float | None, float] | None
    calibration_ci: dict[float | None, Interval] | None
    readings: int
    confidence: float

    def radio_section(self) -> dict[str, Any]:
        """The mission file's ``radio:`` section these values describe."""
        radio: dict[str, Any] = {
            "tx_power_dbm": self.tx_power_dbm,
            "path_loss": {"pl0_db": round(self.pl0_db, 2), "d0_m": self.d0_m,
                          "exponent": round(self.exponent, 3)},
            "shadowing_sigma_db": round(self.sigma_db, 2),
        }
        if self.calibration_db is not None:
            offsets = {g: round(o, 2) for g, o in self.calibration_db.items()}
            radio["options"] = {"calibration_db": offsets.get(None, offsets)}
        return {"radio": radio}

    def report(self) -> str:
        """The fit as lines of text, with intervals."""
        pct = f"{100 * self.confidence:g}%"

        def line(name: str, value: float, ci: Interval | None, unit: str) -> str:
            interval = "(reference)" if ci is None else f"[{ci[0]:.2f}, {ci[1]:.2f}] ({pct})"
            return f"{name:<16} {value:9.2f} {unit:<3} {interval}"

        lines = [f"{self.readings} readings, Ptx {self.tx_power_dbm:g} dBm, d0 {self.d0_m:g} m",
                 line("PL0", self.pl0_db, self.pl0_ci, "dB"),
                 line("exponent", self.exponent, self.exponent_ci, ""),
                 line("sigma", self.sigma_db, self.sigma_ci, "dB")]
        if self.calibration_db is not None and self.calibration_ci is not None:
            for gain, offset in self.calibration_db.items():
                name = "dBFS->dBm offset" if gain is None else f"offset @ {gain:g} dB"
                lines.append(line(name, offset, self.calibration_ci[gain], "dB"))
        return "\n".join(lines)


def fit_path_loss(distance_m: npt.ArrayLike, rssi: npt.ArrayLike, *, tx_power_dbm: float,
                  d0_m: float = 1.0, reference_pl0_db: float | None = None,
                  confidence: float = 0.95,
                  gain_db: npt.ArrayLike | None = None) -> PathLossFit:
    """Least-squares fit of eq. (1) to readings ``rssi`` at ``distance_m`` (metres).

    ``rssi`` is in dBm, or in dBFS when ``reference_pl0_db`` is given (then the dBFS -> dBm
    offset is fitted instead of PL0, one per receiver gain of ``gain_db`` when given).
    Non-finite readings are dropped; at least 3 readings at 2 or more distances are needed,
    and one more per further gain.
    """
    d = np.asarray(distance_m, dtype=float)
    y = np.asarray(rssi, dtype=float)
    gains = (np.full(d.shape, np.nan) if gain_db is None or reference_pl0_db is None
             else np.asarray(gain_db, dtype=float))
    keep = np.isfinite(d) & np.isfinite(y) & (d > 0)
    d, y, gains = d[keep], y[keep], gains[keep]
    n = d.size
    x = np.log10(d / d0_m)
    known = np.isfinite(gains)
    if known.any() and not known.all():
        raise ConfigError("gain_db", "some readings have a gain and some not; give every "
                                     "reading its gain, or none")
    levels: list[float | None] = [None]
    if known.all() and n:
        levels = [*sorted({float(g) for g in gains})]
    if n < len(levels) + 2 or np.ptp(x) == 0:
        raise ConfigError("calibrate", f"need >= {len(levels) + 2} finite readings at >= 2 "
                                       f"distances, got {n}")
    indicators = [np.ones(n) if g is None else (gains == g).astype(float) for g in levels]
    design = np.column_stack([*indicators, x])  # y = A_g + b x
    if np.linalg.matrix_rank(design) < design.shape[1]:
        raise ConfigError("calibrate", "the readings do not tell the gains' offsets and the "
                                       "slope apart: read every gain at >= 2 distances, or "
                                       "two gains at one distance and one at another")
    beta, *_ = np.linalg.lstsq(design, y, rcond=None)
    residuals = y - design @ beta
    dof = n - design.shape[1]
    s2 = float(residuals @ residuals) / dof  # s^2 = SSR / (n - p)
    cov = s2 * np.linalg.inv(design.T @ design)  # Var(beta) = s^2 (X'X)^-1
    t = float(stats.t.ppf(0.5 + confidence / 2, dof))
    slope, half_b = float(beta[-1]), t * math.sqrt(cov[-1, -1])
    intercept, half_a = float(beta[0]), t * math.sqrt(cov[0, 0])
    exponent = -slope / 10.0  # slope = -10 alpha
    exponent_ci = ((-slope - half_b) / 10.0, (-slope + half_b) / 10.0)
    chi_hi = float(stats.chi2.ppf(0.5 + confidence / 2, dof))
    chi_lo = float(stats.chi2.ppf(0.5 - confidence / 2, dof))
    sigma_ci = (math.sqrt(dof * s2 / chi_hi), math.sqrt(dof * s2 / chi_lo))
    if reference_pl0_db is None:  # A = Ptx - PL0
        pl0 = tx_power_dbm - intercept
        return PathLossFit(tx_power_dbm=tx_power_dbm, d0_m=d0_m, pl0_db=float(pl0),
                           pl0_ci=(float(pl0 - half_a), float(pl0 + half_a)),
                           exponent=float(exponent), exponent_ci=exponent_ci,
                           sigma_db=math.sqrt(s2), sigma_ci=sigma_ci, calibration_db=None,
                           calibration_ci=None, readings=n, confidence=confidence)
    offsets: dict[float | None, float] = {}
    intervals: dict[float | None, Interval] = {}
    for k, gain in enumerate(levels):
        offset = tx_power_dbm - reference_pl0_db - float(beta[k])  # C_g = Ptx - PL0_ref - A_g
        half = t * math.sqrt(cov[k, k])
        offsets[gain], intervals[gain] = offset, (offset - half, offset + half)
    return PathLossFit(tx_power_dbm=tx_power_dbm, d0_m=d0_m, pl0_db=reference_pl0_db,
                       pl0_ci=None, exponent=float(exponent), exponent_ci=exponent_ci,
                       sigma_db=math.sqrt(s2), sigma_ci=sigma_ci, calibration_db=offsets,
                       calibration_ci=intervals, readings=n, confidence=confidence)


@dataclass(frozen=True, kw_only=True)
class Readings:
    """Readings at known distances: metres, and dBm (or dBFS when ``in_dbfs``), with the
    receiver gain of each (dB; None when the file has none)."""

    distance_m: npt.NDArray[np.float64]
    rssi: npt.NDArray[np.float64]
    in_dbfs: bool
    source: str
    gain_db: npt.NDArray[np.float64] | None = None


def read_csv(path: str | Path, prefer_dbfs: bool = False) -> Readings:
    """A CSV with a header: ``distance_m`` and ``rssi_dbm`` or ``power_dbfs`` columns (with
    both, ``power_dbfs`` when ``prefer_dbfs``: a calibration's raw readings), and optionally
    ``gain_db``: the bench file ``companion radio measure --append`` writes. Read as the
    analysis reads CSVs (:mod:`companion.csv_table`: ``,``, ``;`` or tab, any case, decimal
    commas with ``;``); an empty ``rssi_dbm``/``power_dbfs`` or ``gain_db`` cell is NaN."""
    table = read_csv_table(Path(path))
    index = {h.strip().lower(): i for i, h in enumerate(table.header)}

    def cells(name: str) -> list[str]:
        i = index[name]
        return [row[i].strip() if i < len(row) else "" for row in table.rows]

    order = ("power_dbfs", "rssi_dbm") if prefer_dbfs else ("rssi_dbm", "power_dbfs")
    value = next((c for c in order if c in index and any(cells(c))), None)
    if "distance_m" not in index or value is None:
        raise ConfigError(str(path), "needs columns distance_m and rssi_dbm (or power_dbfs)")

    def numbers(name: str) -> npt.NDArray[np.float64]:
        return np.array([table.number(c) if c else math.nan for c in cells(name)])

    try:
        distance = np.array([table.number(c) for c in cells("distance_m")])
        rssi = numbers(value)
        gain = numbers("gain_db") if "gain_db" in index else None
    except ValueError as e:
        raise ConfigError(str(path), f"not a number: {e}") from None
    return Readings(distance_m=distance, rssi=rssi, in_dbfs=value == "power_dbfs",
                    source=str(path), gain_db=gain)


def read_flight(path: str | Path,
                target_enu_m: tuple[float, float, float] | None = None) -> Readings:
    """A field log's measurements: ``true_range_m`` where the log knows the target, else the
    distance to ``target_enu_m`` (ENU metres)."""
    log = read_field_log(path)
    if target_enu_m is not None:
        target = np.asarray(target_enu_m, dtype=float)
        distance = np.array([math.dist((m.east_m, m.north_m, m.up_m), target)
                             for m in log.measurements])
    elif log.measurements and all(m.true_range_m is not None for m in log.measurements):
        distance = np.array([float(m.true_range_m or 0.0) for m in log.measurements])
    else:
        raise ConfigError("--target", f"{path}: the log does not know the target; give its "
                                      "position (east,north,up metres)")
    rssi = np.array([m.rssi_dbm for m in log.measurements], dtype=float)
    return Readings(distance_m=distance, rssi=rssi, in_dbfs=False, source=str(path))


def write_radio_section(fit: PathLossFit, path: str | Path) -> Path:
    """Write the ``radio:`` section (YAML) to paste into a mission file; returns the path."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    header = f"# companion calibrate: {fit.readings} readings\n"
    p.write_text(header + yaml.safe_dump(fit.radio_section(), sort_keys=False), encoding="utf-8")
    return p
