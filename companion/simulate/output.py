"""What ``companion simulate`` writes: the summary table (the paper's Table I), CSV files and the
figures matching the paper's Fig. 4 (SRL vs DRL at a fixed target), Fig. 5 (RMSE over the flight
averaged over the target grid) and Fig. 6 (CDF of the long-term RMSE).

Waypoint indices in the CSV files are 1-based, as the paper's index i; with continuous sampling
the anchors are bins (``bin_index``, 1-based too).
"""

from __future__ import annotations

import csv
import math
from collections.abc import Iterable
from dataclasses import astuple, dataclass, fields
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from companion.localization.bounds import crlb_m
from companion.localization.metrics import (
    empirical_cdf,
    long_term,
    reliability,
    required_flight_distance_m,
)
from companion.simulate.monte_carlo import SimulationResult, channel_bound_applies

if TYPE_CHECKING:
    from matplotlib.figure import Figure

PANELS: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("LLS-CON, CON-I, CON-II", ("CON", "CON-I", "CON-II")),
    ("LLS-CUM", ("CUM",)),
    ("LLS-FML, FMLM", ("FML", "FMLM")),
    ("LLS-CHLM", ("CHLM",)),
    ("LLS-CLS", ("CLS",)),
    ("WLLS, ML, ML-PL0, HYBRID", ("WLLS", "ML", "ML-PL0", "HYBRID")),
)


@dataclass(frozen=True)
class SummaryRow:
    """One line of summary.csv: the paper's Table I criteria for a strategy x reference."""

    targets: str
    strategy: str
    reference: str
    long_term_rmse_m: float
    long_term_var_m2: float
    flight_distance_m: float | None
    reliability: float
    rmse_rises: int
    no_fix_fraction: float
    final_coverage: float
    crlb_m: float
    crlb_flight_distance_m: float | None
    crlb_unknown_pl0_m: float
    """The full anchor set's CRLB with the transmit power unknown (the yardstick of ML-PL0)."""
    crlb_3d_m: float
    """The full anchor set's CRLB of the 3D position (target altitude unknown, PL0 known)."""
    crlb_model: str
    """What ``crlb_m`` and ``crlb_flight_distance_m`` bound: ``assumed`` (the estimators'
    model, the world as assumed) or ``channel`` (the true world with PL0 and the exponent
    unknown and the shadowing's correlation; ``crlb_unknown_pl0_m`` and ``crlb_3d_m`` stay the
    assumed model's)."""


def summarize(result: SimulationResult, targets: str, threshold_m: float,
              beta_m: float) -> list[SummaryRow]:
    """Table I rows of a result: accuracy from per-target final RMSE, the rest from the
    target-averaged RMSE curve. A waypoint counts as below theta only once every trial of every
    target has an estimate; ``final_coverage`` is the fraction that has one at the end."""
    rows = []
    crlb_curve = result.crlb_m.mean(axis=0)
    crlb_final = float(crlb_curve[-1])
    crlb_distance = required_flight_distance_m(crlb_curve, result.distance_m, threshold_m)
    spec, channel = result.spec, result.spec.channel
    variants = [float(np.mean(crlb_m(spec.anchors_enu_m, spec.targets_enu_m, channel.exponent,
                                     channel.shadowing_sigma_db, **kw)))
                for kw in ({"unknown_pl0": True}, {"dims": 3})]
    model = "channel" if channel_bound_applies(spec) else "assumed"
    for (strategy, reference), curves in result.curves.items():
        curve = curves.rmse_m.mean(axis=0)
        lt = long_term(curves.rmse_m[:, -1])
        rel = reliability(curve, beta_m)
        rows.append(SummaryRow(
            targets=targets,
            strategy=strategy,
            reference=reference,
            long_term_rmse_m=lt.mean_m,
            long_term_var_m2=lt.var_m2,
            flight_distance_m=required_flight_distance_m(
                curve, result.distance_m, threshold_m, (curves.coverage >= 1.0).all(axis=0)),
            reliability=rel.gamma,
            rmse_rises=rel.rises,
            no_fix_fraction=curves.no_fix_fraction,
            final_coverage=float(curves.coverage[:, -1].mean()),
            crlb_m=crlb_final,
            crlb_flight_distance_m=crlb_distance,
            crlb_unknown_pl0_m=variants[0],
            crlb_3d_m=variants[1],
            crlb_model=model,
        ))
    return rows


def write_summary_csv(path: Path, rows: Iterable[SummaryRow]) -> None:
    """summary.csv; an empty flight_distance_m means theta is never held."""
    with path.open("w", newline="", encoding="utf-8") as f:
        out = csv.writer(f)
        out.writerow([fl.name for fl in fields(SummaryRow)])
        for row in rows:
            out.writerow(["" if v is None else _fmt(v) for v in astuple(row)])


def write_curves_csv(path: Path, results: dict[str, SimulationResult]) -> None:
    """rmse_curves.csv: the target-averaged RMSE per waypoint of every strategy x reference."""
    with path.open("w", newline="", encoding="utf-8") as f:
        out = csv.writer(f)
        binned = any(r.spec.sampling is not None for r in results.values())
        out.writerow(["targets", "strategy", "reference",
                      "bin_index" if binned else "waypoint_index", "flight_distance_m",
                      "rmse_m"])
        for label, result in results.items():
            for (strategy, reference), curves in result.curves.items():
                curve = curves.rmse_m.mean(axis=0)
                for i, (dist, value) in enumerate(zip(result.distance_m, curve, strict=True)):
                    out.writerow([label, strategy, reference, i + 1, _fmt(dist),
                                  "" if math.isnan(value) else _fmt(value)])


def format_table(rows: list[SummaryRow], threshold_m: float) -> str:
    """The Table I equivalent as fixed-width text."""
    head = (f"{'targets':8} {'strategy':8} {'ref':4} {'flight dist (m)':>15} "
            f"{'accuracy (m) (var m^2)':>24} {'reliability':>11} {'no fix':>7} {'covered':>7}")
    lines = [head, "-" * len(head)]
    for r in rows:
        dist = "-" if r.flight_distance_m is None else f"{r.flight_distance_m:,.0f}"
        acc = f"{r.long_term_rmse_m:.3f} ({r.long_term_var_m2:.3f})"
        lines.append(f"{r.targets:8} {r.strategy:8} {r.reference:4} {dist:>15} {acc:>24} "
                     f"{r.reliability:>11.3f} {r.no_fix_fraction:>7.1%} {r.final_coverage:>7.1%}")
    for targets in dict.fromkeys(r.targets for r in rows):
        r = next(r for r in rows if r.targets == targets)
        limit = "-" if r.crlb_flight_distance_m is None else f"{r.crlb_flight_distance_m:,.0f} m"
        if r.crlb_model == "channel":
            lines.append(f"{targets}: channel CRLB of all anchors {r.crlb_m:.3f} m (the true "
                         "world's exponent, sigma and shadowing correlation, PL0 and exponent "
                         f"unknown; the assumed model's: PL0 unknown {r.crlb_unknown_pl0_m:.3f} "
                         f"m, 3D {r.crlb_3d_m:.3f} m); flight-distance limit (target-averaged "
                         f"channel CRLB stays below theta) {limit}")
            continue
        lines.append(f"{targets}: CRLB of all anchors {r.crlb_m:.3f} m (PL0 unknown "
                     f"{r.crlb_unknown_pl0_m:.3f} m, 3D {r.crlb_3d_m:.3f} m); flight-distance "
                     f"limit (target-averaged CRLB stays below theta) {limit}")
    lines.append(f"flight dist: distance after which the RMSE stays below theta = "
                 f"{threshold_m:g} m ('-': never); no fix: estimates without a fresh fix; "
                 "covered: trials with an estimate at the end")
    return "\n".join(lines)


def _fmt(value: object) -> str:
    """CSV text of a value: floats with up to 10 significant digits."""
    return f"{value:.10g}" if isinstance(value, float) else str(value)


def write_figures(out_dir: Path, results: dict[str, SimulationResult],
                  threshold_m: float) -> list[Path]:
    """The paper's Fig. 4, 5 and 6 as PNG files (those the results allow); returns the paths."""
    written = []
    if "fixed" in results:
        t = results["fixed"].spec.targets_enu_m[0]
        fig = _panels(results["fixed"], threshold_m, both_references=True)
        fig.suptitle(f"SRL (dashed) vs DRL (solid), target at ({t[0]:g}, {t[1]:g}, {t[2]:g}) m")
        written.append(_save(fig, out_dir / "fig4_fixed_target_srl_vs_drl.png"))
    if "grid" in results:
        grid = results["grid"]
        fig = _panels(grid, threshold_m, both_references=False)
        fig.suptitle(f"RMSE averaged over {len(grid.spec.targets_enu_m)} targets")
        written.append(_save(fig, out_dir / "fig5_grid_rmse.png"))
        written.append(_save(_cdf_figure(grid), out_dir / "fig6_long_term_rmse_cdf.png"))
    return written


def _panels(result: SimulationResult, threshold_m: float, both_references: bool) -> Figure:
    """One panel per strategy family of RMSE against flight distance (log scale)."""
    strategies = [s for s, _ in result.curves]
    grouped = [(title, [s for s in members if s in strategies]) for title, members in PANELS]
    known = {s for _, members in PANELS for s in members}
    others = [s for s in dict.fromkeys(strategies) if s not in known]
    panels = [(title, members) for title, members in grouped if members]
    if others:
        panels.append(("Other", others))
    from matplotlib.figure import Figure  # here: --no-figures never loads matplotlib

    fig = Figure(figsize=(4.2 * len(panels), 3.8), layout="constrained")
    axes = fig.subplots(1, len(panels), squeeze=False, sharey=True)
    references = sorted({r for _, r in result.curves})
    bound_label = "channel CRLB" if channel_bound_applies(result.spec) else "CRLB"
    shown = references if both_references else [("DRL" if "DRL" in references else references[0])]
    for ax, (title, members) in zip(axes[0], panels, strict=True):
        for i, strategy in enumerate(members):
            color = f"C{i}"
            for ref in shown:
                curve = result.curves[(strategy, ref)].rmse_m.mean(axis=0)
                ax.plot(result.distance_m, curve, color=color,
                        linestyle="--" if ref == "SRL" and both_references else "-",
                        label=f"{strategy} {ref}" if both_references else strategy)
        ax.plot(result.distance_m, result.crlb_m.mean(axis=0), color="black", linewidth=0.8,
                linestyle=":", label=bound_label)
        ax.axhline(threshold_m, color="grey", linewidth=0.8, linestyle=":")
        ax.set_yscale("log")
        ax.set_title(title)
        ax.set_xlabel("flight distance (m)")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)
    axes[0][0].set_ylabel("RMSE (m)")
    return fig


def _cdf_figure(result: SimulationResult) -> Figure:
    """CDF over targets of the long-term RMSE of every strategy (DRL where evaluated)."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(6, 4), layout="constrained")
    ax = fig.subplots()
    references = {r for _, r in result.curves}
    ref = "DRL" if "DRL" in references else min(references)
    for (strategy, reference), curves in result.curves.items():
        if reference != ref:
            continue
        x, f = empirical_cdf(curves.rmse_m[:, -1])
        if x.size:
            ax.step(np.concatenate([[x[0]], x]), np.concatenate([[0.0], f]), where="post",
                    label=strategy)
    ax.set_xscale("log")
    ax.set_xlabel("long-term RMSE (m)")
    ax.set_ylabel("CDF")
    ax.set_title(f"CDF of long-term RMSE over targets ({ref})")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7)
    return fig


def _save(fig: Figure, path: Path) -> Path:
    fig.savefig(path, dpi=110)
    return path
