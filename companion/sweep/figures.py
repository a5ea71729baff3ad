"""Figures of a sweep's results table: long-term RMSE and required flight distance against
shadowing sigma per strategy, and the best altitude per sigma."""

from __future__ import annotations

import csv
import math
from collections import defaultdict
from pathlib import Path

from matplotlib.figure import Figure

SIGMA = "radio.shadowing_sigma_db"
ALTITUDE = "flight.altitude_m"


def _read(path: Path) -> list[dict[str, str]]:
    with path.open(newline="", encoding="utf-8") as f:
        return list(csv.DictReader(f))


def _value(text: str) -> float:
    return float(text) if text not in ("", None) else math.nan


def write_sweep_figures(results_csv: Path, out_dir: Path) -> list[Path]:
    """The figures the axes allow (sigma needed; altitude adds the best-altitude figure).

    Each strategy's curve takes, at every sigma, its best value over the other axes (DRL rows,
    grid targets where present); the dotted line is the CRLB limit (issue 7's yardstick)."""
    rows = [r for r in _read(results_csv) if r["reference"] == "DRL"]
    if not rows or SIGMA not in rows[0]:
        return []
    if any(r["targets"] == "grid" for r in rows):
        rows = [r for r in rows if r["targets"] == "grid"]
    written = []
    for column, label, name in (("long_term_rmse_m", "long-term RMSE (m)", "sweep_rmse_vs_sigma"),
                                ("flight_distance_m", "required flight distance (m)",
                                 "sweep_distance_vs_sigma")):
        best: dict[str, dict[float, float]] = defaultdict(dict)
        for r in rows:
            sigma, value = float(r[SIGMA]), _value(r[column])
            current = best[r["strategy"]].get(sigma, math.inf)
            if not math.isnan(value) and value < current:
                best[r["strategy"]][sigma] = value
        fig = Figure(figsize=(6.5, 4.2), layout="constrained")
        ax = fig.subplots()
        for strategy, by_sigma in best.items():
            xs = sorted(by_sigma)
            ax.plot(xs, [by_sigma[x] for x in xs], marker="o", label=strategy)
        limit = _best_limit(rows, "crlb_m" if column == "long_term_rmse_m"
                            else "crlb_flight_distance_m")
        if limit:
            xs = sorted(limit)
            ax.plot(xs, [limit[x] for x in xs], color="black", linestyle=":",
                    label="CRLB limit")
        ax.set_xlabel("shadowing sigma (dB)")
        ax.set_ylabel(label)
        if column == "long_term_rmse_m":
            ax.set_yscale("log")
        ax.set_title(f"{label}, best over the other axes (DRL)")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)
        path = out_dir / f"{name}.png"
        fig.savefig(path, dpi=110)
        written.append(path)
    if ALTITUDE in rows[0]:
        written.append(_best_altitude(rows, out_dir / "sweep_best_altitude.png"))
    return written


def _best_limit(rows: list[dict[str, str]], column: str) -> dict[float, float]:
    """The CRLB limit at each sigma, the lowest over the other axes (absent in older tables)."""
    limit: dict[float, float] = {}
    for r in rows:
        value = _value(r.get(column, ""))
        sigma = float(r[SIGMA])
        if not math.isnan(value) and value < limit.get(sigma, math.inf):
            limit[sigma] = value
    return limit


def _best_altitude(rows: list[dict[str, str]], path: Path) -> Path:
    """Per strategy, the altitude with the lowest long-term RMSE at each sigma."""
    best: dict[str, dict[float, tuple[float, float]]] = defaultdict(dict)
    for r in rows:
        sigma, alt, value = float(r[SIGMA]), float(r[ALTITUDE]), _value(r["long_term_rmse_m"])
        if math.isnan(value):
            continue
        if value < best[r["strategy"]].get(sigma, (math.inf, 0.0))[0]:
            best[r["strategy"]][sigma] = (value, alt)
    fig = Figure(figsize=(6.5, 4.2), layout="constrained")
    ax = fig.subplots()
    for strategy, by_sigma in best.items():
        xs = sorted(by_sigma)
        ax.plot(xs, [by_sigma[x][1] for x in xs], marker="o", label=strategy)
    ax.set_xlabel("shadowing sigma (dB)")
    ax.set_ylabel("best altitude (m)")
    ax.set_title("altitude with the lowest long-term RMSE (DRL)")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7)
    fig.savefig(path, dpi=110)
    return path
