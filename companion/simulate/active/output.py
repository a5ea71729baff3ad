"""What ``companion simulate --search active`` adds: the active-search table beside the fixed
lawnmower and ``active_search.csv`` (one row per target)."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from companion.simulate.active import ActiveResult, ActiveSetup
from companion.simulate.monte_carlo import SimulationSpec

COLUMNS = ("targets", "target_index", "east_m", "north_m", "final_rmse_m", "lawnmower_rmse_m",
           "flown_crlb_m", "flight_distance_m", "lawnmower_distance_m", "replanned",
           "fell_back")


def write_active_csv(path: Path, results: dict[str, tuple[SimulationSpec, ActiveResult]]
                     ) -> None:
    """active_search.csv: per target, metres and fractions of trials."""
    with path.open("w", newline="", encoding="utf-8") as f:
        out = csv.writer(f)
        out.writerow(COLUMNS)
        for label, (spec, r) in results.items():
            for i, target in enumerate(spec.targets_enu_m):
                out.writerow([label, i, f"{target[0]:.3f}", f"{target[1]:.3f}"] + [
                    f"{float(v):.6g}" for v in (r.final_rmse_m[i], r.lawnmower_rmse_m[i],
                                                r.flown_crlb_m[i], r.distance_m[i],
                                                r.lawnmower_distance_m, r.replanned[i],
                                                r.fell_back[i])])


def format_active_table(results: dict[str, tuple[SimulationSpec, ActiveResult]],
                        setup: ActiveSetup) -> str:
    """The printed comparison, averaged over each experiment's targets."""
    s = setup.search
    lines = [f"active search: primary {setup.strategy}, re-plan below {s.trigger_error_m:g} m "
             f"95 % radius, 2 legs x {s.leg_points} waypoints",
             f"{'targets':8} {'replanned':>9} {'fell back':>9} {'flight dist (m)':>16} "
             f"{'lawnmower (m)':>14} {'final RMSE (m)':>15} {'lawnmower (m)':>14} "
             f"{'CRLB flown (m)':>15}"]
    for label, (_, r) in results.items():
        lines.append(f"{label:8} {r.replanned.mean():>9.1%} {r.fell_back.mean():>9.1%} "
                     f"{r.distance_m.mean():>16,.0f} {r.lawnmower_distance_m:>14,.0f} "
                     f"{np.nanmean(r.final_rmse_m):>15.3f} {np.nanmean(r.lawnmower_rmse_m):>14.3f}"
                     f" {np.nanmean(r.flown_crlb_m):>15.3f}")
    lines.append("final RMSE: of the estimate where the search ended; lawnmower: the same "
                 "estimator and noise over the whole survey; CRLB flown: of the anchors each "
                 "trial flew, at the truth")
    return "\n".join(lines)
