"""Can any estimator reach the channel CRLB in the realistic world? ML-CH against the exact
likelihood and against both bounds, at the mission's shadowing and at less. Prints figures, not
a test (docs/realistic.md, section 1).

    python benchmarks/studies/bound_attainment.py [--trials 40] [--sigmas 7 3.5 1.75] [--smoke]

missions/realistic.yaml's 9 interior targets of the 5 x 5 grid, seed 1, the draws of
benchmarks/realistic.py (its 361 bins of 10 m), with the dipole and with an isotropic receiving
antenna, at each shadowing sigma (dB; everything else the mission's). Per trial, on all bins:

* **ML-CH**: ``fit_channel`` on every bin (the area constraint, dc estimated, its own starts),
  what the flight's ML-CH gives at the end (a direct fit, not the tracker's warm starts);
* **exact ML**: the true world known but for (east, north, A, n): each bin's mean is the mean
  over the bin's read positions of A - 10 n log10 d + G (G the true antenna's gain), the
  shadowing's covariance the true one (sigma^2 Rbar, ``channel_bound.anchor_correlation`` at the
  world's dc), the bins a trial lost dropped from it; (A, n) profiled by generalised least
  squares, the position found on a 5 m grid over the survey and refined (Nelder-Mead). Left
  out: the sensitivity's censoring and a bin's lost readings (the means are over all its read
  positions), the only parts of the world it does not know;
* **channel CRLB**: the Monte Carlo's ``crlb_m`` (the bins' correlation, PL0 and n unknown, no
  antenna; ``monte_carlo.crlb_column_m``);
* **exact CRLB**: the bound of the exact ML's own model (the antenna in the mean; the Jacobian
  by central differences of the same bin means), over the bins every trial kept.

RMSE is over trials per target, averaged over the targets. If the bound is right and merely not
attained at this noise, the exact ML's ratio to its own bound falls towards 1 as sigma falls.
"""

from __future__ import annotations

import argparse
import itertools
import math
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import numpy.typing as npt
from scipy.linalg import cho_factor, cho_solve
from scipy.optimize import minimize

from companion.config import Mission, load_mission, with_overrides
from companion.localization.area import AreaBox
from companion.localization.ml_channel import fit_channel
from companion.mission import area_corners_enu_m
from companion.simulate import SimulationSpec, draw_ranges_m, experiments
from companion.simulate.channel_bound import JITTER, anchor_correlation
from companion.simulate.monte_carlo import crlb_column_m
from companion.world import ANTENNAS

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # goals.py, realistic.py
from goals import on_boundary

FloatArray = npt.NDArray[np.float64]
MISSION = "missions/realistic.yaml"
GRID_STEP_M = 5.0
"""The exact ML's coarse search: every 5 m over the survey."""
GOAL_RATIO = 1.3
DIFFERENCE_M = 0.01
"""The exact CRLB's central-difference step, metres."""
CHUNK = 128
"""Candidates whose bin means are computed at once (128 x 10,801 readings: about 30 MB a
temporary)."""


class BinMeans:
    """The bins' mean regressors at candidate emitter positions: mean over each bin's read
    positions of -10 log10 d and of the antenna's gain G (dB), the emitter at height ``z_m``."""

    def __init__(self, spec: SimulationSpec, antenna: Callable[..., FloatArray] | None,
                 z_m: float) -> None:
        assert spec.sampling is not None
        self.readings = spec.sampling.readings_enu_m
        self.starts = spec.sampling.starts
        self.counts = spec.sampling.counts
        self.antenna, self.z_m = antenna, z_m

    def __call__(self, xy: FloatArray) -> tuple[FloatArray, FloatArray]:
        """(-10 log10 d, G) bin means (C, M) at candidates ``xy`` (C, 2), computed
        ``CHUNK`` candidates at a time (the grid's 3,721 x 10,801 readings would otherwise
        take gigabytes of temporaries)."""
        parts = [self._means(xy[i:i + CHUNK]) for i in range(0, len(xy), CHUNK)]
        return (np.concatenate([p[0] for p in parts]), np.concatenate([p[1] for p in parts]))

    def _means(self, xy: FloatArray) -> tuple[FloatArray, FloatArray]:
        offset = self.readings[None, :, :] - np.column_stack([xy, np.full(len(xy), self.z_m)]
                                                             )[:, None, :]
        horizontal = np.hypot(offset[..., 0], offset[..., 1])
        distance = np.hypot(horizontal, offset[..., 2])
        log_term = -10.0 * np.log10(np.maximum(distance, 1e-6))
        gain = (np.zeros_like(distance) if self.antenna is None
                else self.antenna(horizontal, offset[..., 2]))
        return (np.add.reduceat(log_term, self.starts, axis=1) / self.counts,
                np.add.reduceat(gain, self.starts, axis=1) / self.counts)


def profile_costs(y: FloatArray, log_term: FloatArray, gain: FloatArray,
                  factor: tuple[FloatArray, bool]) -> FloatArray:
    """The GLS cost (C,) of the bins' dB means ``y`` (K,) at candidates whose regressors are
    ``log_term`` and ``gain`` (C, K), (A, n) profiled, the bins' covariance's Cholesky
    ``factor``: min over (A, n) of r^T Sigma^-1 r, r = y - A - n log_term - G."""
    c = len(log_term)
    resid0 = y[None, :] - gain  # (C, K)
    solved = cho_solve(factor, np.column_stack([np.ones(len(y)), log_term.T, resid0.T]))
    s_one, s_log, s_res = solved[:, 0], solved[:, 1:c + 1], solved[:, c + 1:]
    one_one = float(s_one.sum())
    one_log = s_log.sum(axis=0)  # 1^T Sigma^-1 L (C,)
    log_log = np.einsum("ck,kc->c", log_term, s_log)
    one_res = s_res.sum(axis=0)
    log_res = np.einsum("ck,kc->c", log_term, s_res)
    res_res = np.einsum("ck,kc->c", resid0, s_res)
    det = one_one * log_log - one_log**2
    # r0^T S r0 - b^T M^-1 b with M = [[1'S1, 1'SL], [1'SL, L'SL]], b = (1'S r0, L'S r0)
    explained = (log_log * one_res**2 - 2.0 * one_log * one_res * log_res
                 + one_one * log_res**2) / det
    return res_res - explained


def exact_ml(y: FloatArray, kept: npt.NDArray[np.bool_], means: BinMeans, area: AreaBox,
             correlation: FloatArray, grid_xy: FloatArray,
             grid_terms: tuple[FloatArray, FloatArray]) -> FloatArray:
    """The exact likelihood's (east, north) (2,) from one trial's bin dB means ``y`` (M,)
    (``kept`` the bins it has): the 5 m grid's best, refined inside the survey."""
    sub = correlation[np.ix_(kept, kept)]
    factor = cho_factor(sub + JITTER * np.eye(len(sub)), lower=True)
    log_term, gain = grid_terms
    costs = profile_costs(y[kept], log_term[:, kept], gain[:, kept], factor)
    best = grid_xy[int(np.argmin(costs))]

    def cost(xy: FloatArray) -> float:
        inside = area.clip(xy[None])[0]
        lt, g = means(inside[None])
        penalty = float(np.sum((xy - inside) ** 2))  # back into the survey
        return float(profile_costs(y[kept], lt[:, kept], g[:, kept], factor)[0]) + penalty

    refined = minimize(cost, best, method="Nelder-Mead",
                       options={"xatol": 0.01, "fatol": 1e-6, "initial_simplex": np.array(
                           [best, best + [GRID_STEP_M, 0.0], best + [0.0, GRID_STEP_M]])})
    return area.clip(refined.x[None])[0]


def exact_bound_m2(means: BinMeans, truth_xy: FloatArray, kept: npt.NDArray[np.bool_],
                   exponent: float, sigma_db: float, correlation: FloatArray) -> FloatArray:
    """The (east, north) block (2, 2) of J^-1 for the exact model at the truth over the bins
    ``kept``, (east, north, A, n) unknown; metres^2."""
    columns = []
    for axis in (0, 1):
        step = np.zeros(2)
        step[axis] = DIFFERENCE_M
        hi, lo = (means((truth_xy + s)[None]) for s in (step, -step))
        columns.append((exponent * (hi[0] - lo[0]) + hi[1] - lo[1])[0] / (2 * DIFFERENCE_M))
    log_term, _ = means(truth_xy[None])
    jac = np.column_stack([*columns, np.ones(log_term.shape[1]), log_term[0]])[kept]
    cov = sigma_db**2 * (correlation[np.ix_(kept, kept)] + JITTER * np.eye(int(kept.sum())))
    info = jac.T @ np.linalg.solve(cov, jac)
    return np.linalg.inv(info)[:2, :2]


def gaussian_bins_db(spec: SimulationSpec, target: int, correlation: FloatArray,
                     sigma_db: float) -> FloatArray:
    """Bins' dB means (trials, M) drawn exactly: each bin's mean over its read positions of the
    world's mean RSSI (eq. 1 at the true exponent and PL0, the antenna) plus N(0, sigma^2 Rbar)
    shadowing (Cholesky); no dropouts, no sensitivity. Seeded (seed, target)."""
    assert spec.sampling is not None
    s = spec.sampling
    mean = spec.world.mean_rssi_dbm(s.readings_enu_m, spec.targets_enu_m[target])
    bins = np.add.reduceat(mean, s.starts) / s.counts
    factor = np.linalg.cholesky(sigma_db**2 * (correlation + JITTER * np.eye(len(bins))))
    rng = np.random.default_rng([spec.seed, target])
    return bins + rng.standard_normal((spec.trials, len(bins))) @ factor.T


def run_world(mission: Mission, antenna: str, sigma_db: float, gaussian: bool
              ) -> dict[str, float]:
    """The four figures (interior RMSE of ML-CH and exact ML, both bounds; metres) of one
    world: its own draws, or ``gaussian`` bins (:func:`gaussian_bins_db`)."""
    world = with_overrides(mission, {"radio.truth.antenna": antenna,
                                     "radio.shadowing_sigma_db": sigma_db})
    spec = experiments(world, ("ML-PL0",), ("DRL",))["grid"]
    assert spec.sampling is not None
    interior = np.flatnonzero(~on_boundary(spec, world))
    area = AreaBox.from_corners(area_corners_enu_m(world.survey.area()))
    truth_channel = spec.world.channel
    correlation = anchor_correlation(spec.sampling.readings_enu_m, spec.sampling.starts,
                                     spec.world.decorrelation_m)
    z_m = float(spec.targets_enu_m[0, 2])
    means = BinMeans(spec, ANTENNAS[antenna], z_m)
    u = np.arange(0.0, area.width_m + 1e-9, GRID_STEP_M)
    v = np.arange(0.0, area.height_m + 1e-9, GRID_STEP_M)
    grid_xy = area.from_local(np.array([(a, b) for a in u for b in v]))
    grid_terms = means(grid_xy)
    channel_bound = crlb_column_m(spec)[:, -1]
    anchors, spans = spec.anchors_enu_m, np.full(len(spec.anchors_enu_m), spec.solver.anchor_span_m)
    sums: dict[str, list[float]] = {"ML-CH": [], "exact ML": [], "channel CRLB": [],
                                    "exact CRLB": []}
    middle = area.from_local(np.array([area.width_m / 2, area.height_m / 2]))
    centre = int(np.argmin(np.linalg.norm(spec.targets_enu_m[:, :2] - middle, axis=1)))
    spread: dict[str, float] = {}
    for t in interior:
        truth = spec.targets_enu_m[t]
        ranges = (spec.channel.distance_m(gaussian_bins_db(spec, int(t), correlation, sigma_db))
                  if gaussian else draw_ranges_m(spec, int(t)))  # (trials, M)
        fit = fit_channel(anchors, ranges, (np.full(3, np.nan),), truth[2], area=spec.solver.area,
                          covariance=False, spans_m=spans)
        ch_error = fit.position_enu_m[:, :2] - truth[:2]
        kept_all = np.isfinite(ranges)
        y_all = -10.0 * spec.channel.exponent * np.log10(ranges)  # dB, up to a constant
        exact_error = np.array([
            exact_ml(y_all[i], kept_all[i], means, area, correlation, grid_xy, grid_terms)
            - truth[:2] for i in range(len(ranges))])
        sums["ML-CH"].append(math.sqrt(np.nanmean(np.sum(ch_error**2, axis=1))))
        sums["exact ML"].append(math.sqrt(np.mean(np.sum(exact_error**2, axis=1))))
        sums["channel CRLB"].append(float(channel_bound[t]))
        bound = exact_bound_m2(means, truth[:2], np.asarray(kept_all.all(axis=0)),
                               truth_channel.exponent, sigma_db, correlation)
        sums["exact CRLB"].append(math.sqrt(float(np.trace(bound))))
        if t == centre:
            spread = {"centre error std e": float(exact_error[:, 0].std()),
                      "centre error std n": float(exact_error[:, 1].std()),
                      "centre bound std e": math.sqrt(bound[0, 0]),
                      "centre bound std n": math.sqrt(bound[1, 1])}
    return {**{k: float(np.mean(v)) for k, v in sums.items()}, **spread}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--trials", type=int, default=40)
    ap.add_argument("--sigmas", type=float, nargs="+", default=[7.0, 3.5, 1.75])
    ap.add_argument("--antennas", nargs="+", default=["dipole", "isotropic"])
    ap.add_argument("--fields", nargs="+", default=["world"],
                    help="world: the simulator's draws (its random-features field, dropouts, "
                         "sensitivity); gaussian: the bins drawn exactly Gaussian")
    ap.add_argument("--smoke", action="store_true",
                    help="seconds: 2 trials, 30 m bins, one sigma (checks the script runs and "
                         "prints its figures; they mean nothing)")
    args = ap.parse_args()
    trials, sigmas = (2, args.sigmas[:1]) if args.smoke else (args.trials, args.sigmas)
    if args.smoke:
        print("smoke run: it checks that the script runs; its figures mean nothing")
    started = time.perf_counter()
    mission = with_overrides(load_mission(MISSION), {
        "simulation.trials": trials, "simulation.grid": 5, "simulation.targets": "grid",
        "search.mode": "lawnmower", **({"localization.bin_m": 30} if args.smoke else {})})
    print(f"== {MISSION}: {trials} trials x 9 interior targets of the 5 x 5 grid; interior "
          f"RMSE (m) and its ratio to each bound ==")
    print(f"{'field':8} {'antenna':9} {'sigma':>5} {'ML-CH':>7} {'exact ML':>8} "
          f"{'channel CRLB':>12} {'exact CRLB':>10} {'ML-CH/ch':>8} {'exact/ch':>8} "
          f"{'exact/ex':>8} {'ML-CH/exact':>11}")
    results = {}
    for field, antenna, sigma in itertools.product(args.fields, args.antennas, sigmas):
        r = results[field, antenna, sigma] = run_world(mission, antenna, sigma,
                                                       field == "gaussian")
        print(f"{field:8} {antenna:9} {sigma:>5.2f} {r['ML-CH']:>7.1f} {r['exact ML']:>8.1f} "
              f"{r['channel CRLB']:>12.1f} {r['exact CRLB']:>10.1f} "
              f"{r['ML-CH'] / r['channel CRLB']:>8.2f} "
              f"{r['exact ML'] / r['channel CRLB']:>8.2f} "
              f"{r['exact ML'] / r['exact CRLB']:>8.2f} "
              f"{r['ML-CH'] / r['exact ML']:>11.2f}", flush=True)
        print(f"{'':24} the centre target: the exact ML's error std (east, north) "
              f"{r['centre error std e']:.2f}, {r['centre error std n']:.2f} m; its bound's "
              f"{r['centre bound std e']:.2f}, {r['centre bound std n']:.2f} m")
    print("ch: the channel CRLB (no antenna), ex: the exact model's CRLB "
          f"({time.perf_counter() - started:.0f} s)")
    report_goals(results, mission.radio.shadowing_sigma_db)


def report_goals(results: dict[tuple[str, str, float], dict[str, float]],
                 sigma_db: float) -> None:
    """Issue 13's efficiency goal as amended (docs/realistic.md, section 1), at the mission's
    sigma on the simulator's draws, where this run has them."""
    pairs = (("dipole", "exact ML", "the exact-likelihood ML (the dipole world)"),
             ("isotropic", "channel CRLB", "the channel CRLB (the isotropic world, where the "
              "bound is attained)"))
    for antenna, yardstick, label in pairs:
        r = results.get(("world", antenna, sigma_db))
        if r is None:
            continue
        ratio = r["ML-CH"] / r[yardstick]
        print(f"goal: ML-CH over interior targets {ratio:.2f} x {label} (<= {GOAL_RATIO}): "
              f"{'met' if ratio <= GOAL_RATIO else 'MISSED'}")


if __name__ == "__main__":
    main()
