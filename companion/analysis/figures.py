"""PNG figures of a replayed flight, drawn with matplotlib's object API (no pyplot state).

Each ``*_figure`` function returns a :class:`~matplotlib.figure.Figure` whose artists carry
labels (``trajectory``, ``measurements``, ``truth``, ...) so they can be inspected before
saving; :func:`write_figures` saves them. Axes are ENU metres about the log's origin.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib import colormaps
from matplotlib.figure import Figure
from matplotlib.patches import Ellipse
from mpl_toolkits.axes_grid1.anchored_artists import AnchoredSizeBar

from companion.analysis.replay import Replay
from companion.analysis.summary import error_curve
from companion.analysis.uncertainty import crlb_covariance_m2, ellipse_axes
from companion.calibrate import PathLossFit, fit_path_loss
from companion.errors import ConfigError
from companion.localization import REFERENCES, STRATEGIES
from companion.localization.metrics import FloatArray

STRATEGY_COLOURS = colormaps["tab20"]
"""One colour per registered strategy (up to 20)."""
ELLIPSE_SIGMAS = 2.0
"""Uncertainty ellipses are drawn at two standard deviations of the CRLB covariance."""


def error_figure(replay: Replay) -> Figure:
    """Error (true, else predicted; metres) against flight distance (metres), one panel per
    reference, one line (and colour) per strategy, with theta."""
    fig = Figure(figsize=(11, 4.5), layout="constrained")
    axes = fig.subplots(1, len(REFERENCES), sharey=True)
    theta = replay.mission.localization.threshold_m
    source = "truth"
    for ax, reference in zip(axes, REFERENCES, strict=True):
        for track in replay.tracks:
            if track.reference != reference:
                continue
            curve, source = error_curve(replay, track)
            ax.plot(replay.flight_distance_m, curve, label=track.strategy, linewidth=1.2,
                    color=STRATEGY_COLOURS(list(STRATEGIES).index(track.strategy) % 20))
        ax.axhline(theta, color="black", linestyle="--", linewidth=0.8, label="theta")
        ax.set_yscale("log")
        ax.set_title(f"{reference}")
        ax.set_xlabel("flight distance (m)")
        ax.grid(True, which="both", alpha=0.3)
    label = "error (m)" if source == "truth" else "predicted error, CRLB (m)"
    axes[0].set_ylabel(label)
    axes[-1].legend(fontsize=8, ncols=2)
    fig.suptitle(f"{replay.log.path.name}: {label} vs flight distance")
    return fig


def _scale_length_m(span_m: float) -> float:
    """A round scale-bar length (1, 2 or 5 x 10^k metres) near a fifth of ``span_m``."""
    target = max(span_m / 5, 1e-3)
    power = 10 ** np.floor(np.log10(target))
    return float(max(s * power for s in (1, 2, 5) if s * power <= target))


def map_figure(replay: Replay) -> Figure:
    """The flight on ENU axes: trajectory, measurements coloured by RSSI (dBm), the primary
    estimate over time, every final estimate with its CRLB ellipse, the truth where known, the
    channel fit's position of a continuous log, and a scale bar. The view spans the anchors,
    the truth and the channel fit (estimates far outside are cut off)."""
    fig = Figure(figsize=(8, 7.5), layout="constrained")
    ax = fig.add_subplot()
    a = replay.anchors_enu_m
    ax.plot(a[:, 0], a[:, 1], color="0.6", linewidth=0.8, label="trajectory", zorder=1)
    points = ax.scatter(a[:, 0], a[:, 1], c=replay.rssi_dbm, cmap="viridis", s=22,
                        label="measurements", zorder=2)
    fig.colorbar(points, ax=ax, label=f"RSSI ({_unit(replay)})", shrink=0.8)
    primary = replay.primary
    track = primary.estimate_enu_m
    ax.plot(track[:, 0], track[:, 1], color="tab:red", linewidth=0.8, marker=".",
            markersize=3, label=f"{primary.name} over time", zorder=3)
    channel = replay.mission.radio.channel()
    finals = np.array([t.estimate_enu_m[-1] for t in replay.tracks])
    ax.scatter(finals[:, 0], finals[:, 1], marker="x", color="black", s=30,
               label="final estimates", zorder=4)
    for t in replay.tracks:
        final = t.estimate_enu_m[-1]
        if not np.isfinite(final).all() or not t.anchor_indices:
            continue
        cov = crlb_covariance_m2(a[list(t.anchor_indices)], final, channel.exponent,
                                 channel.shadowing_sigma_db)
        if cov is None:
            continue
        width, height, angle = ellipse_axes(cov, ELLIPSE_SIGMAS)
        ax.add_patch(Ellipse((final[0], final[1]), width, height, angle=angle, fill=False,
                             edgecolor="black", linewidth=0.6, alpha=0.6, gid=t.name))
    shown = [a[:, :2]]
    if replay.truth_enu_m is not None:
        ax.scatter([replay.truth_enu_m[0]], [replay.truth_enu_m[1]], marker="*", s=180,
                   color="gold", edgecolor="black", label="truth", zorder=5)
        shown.append(replay.truth_enu_m[None, :2])
    if replay.channel_fit is not None:
        at = replay.channel_fit.position_enu_m
        ax.scatter([at[0]], [at[1]], marker="P", s=90, color="tab:orange", edgecolor="black",
                   label="channel fit", zorder=5)
        shown.append(at[None, :2])
    # the view: the anchors, the truth and the channel fit, not a far-off estimate's ellipse
    lo, hi = np.min(np.vstack(shown), axis=0), np.max(np.vstack(shown), axis=0)
    margin = 0.15 * float(max(np.max(hi - lo), 1.0))
    ax.set_xlim(lo[0] - margin, hi[0] + margin)
    ax.set_ylim(lo[1] - margin, hi[1] + margin)
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="upper left", fontsize=8)
    span = float(max(np.ptp(a[:, 0]), np.ptp(a[:, 1]), 1.0))
    length = _scale_length_m(span)
    ax.add_artist(AnchoredSizeBar(ax.transData, length, f"{length:g} m", "lower right",
                                  frameon=True, size_vertical=span / 200))
    ax.set_title(f"{replay.log.path.name}: map (ENU about the origin, "
                 f"ellipses {ELLIPSE_SIGMAS:g} sigma CRLB)")
    return fig


def _unit(replay: Replay) -> str:
    """The log's RSSI unit: dBm, or dB (uncalibrated)."""
    return str(replay.imported.get("rssi_unit", "dBm"))


def rssi_distances_m(replay: Replay) -> tuple[FloatArray, str]:
    """Distances (metres) to pair with the anchors' RSSI: the true ranges where known, else the
    3D distance to the primary strategy's final estimate; and which one."""
    true = replay.true_range_m
    if np.isfinite(true).any():
        return true, "true distance"
    final = replay.primary.estimate_enu_m[-1]
    return np.linalg.norm(replay.anchors_enu_m - final, axis=1), "distance to final estimate"


def path_loss_fit(replay: Replay) -> PathLossFit | None:
    """Eq. (1) fitted to the flight's readings (see :func:`rssi_distances_m`) by
    ``companion calibrate``'s least squares; None with too few readings or distances."""
    distance, _ = rssi_distances_m(replay)
    radio = replay.mission.radio
    try:
        return fit_path_loss(distance, replay.rssi_dbm, tx_power_dbm=radio.tx_power_dbm,
                             d0_m=radio.path_loss.d0_m)
    except ConfigError:
        return None


def fitted_rssi_dbm(fit: PathLossFit, distance_m: FloatArray) -> FloatArray:
    """The fitted median RSSI (dBm) at ``distance_m`` (metres): Ptx - PL0 - 10 alpha log10(d/d0)."""
    return fit.tx_power_dbm - fit.pl0_db - 10 * fit.exponent * np.log10(distance_m / fit.d0_m)


def rssi_figure(replay: Replay) -> Figure:
    """RSSI (dBm) against distance (metres, log axis) with the fitted path-loss line."""
    fig = Figure(figsize=(7, 4.5), layout="constrained")
    ax = fig.add_subplot()
    distance, which = rssi_distances_m(replay)
    ax.scatter(distance, replay.rssi_dbm, s=14, label="readings")
    fit = path_loss_fit(replay)
    if fit is not None:
        finite = distance[np.isfinite(distance) & (distance > 0)]
        d = np.geomspace(finite.min(), finite.max(), 100)
        ax.plot(d, fitted_rssi_dbm(fit, d), color="tab:red",
                label=f"fit: PL0 {fit.pl0_db:.1f} dB, exponent {fit.exponent:.2f}, "
                      f"sigma {fit.sigma_db:.1f} dB")
    ax.set_xscale("log")
    ax.set_xlabel(f"{which} (m)")
    ax.set_ylabel(f"RSSI ({_unit(replay)})")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(f"{replay.log.path.name}: RSSI vs distance")
    return fig


def residual_figure(replay: Replay) -> Figure:
    """The fitted channel's residuals (dB) of every usable reading against travel along the
    path (metres), and their autocorrelation against lag (metres) with the fitted
    c exp(-lag / dc). Only for a log with a channel fit."""
    fit = replay.channel_fit
    if fit is None:
        raise ConfigError("figures", "the residual figure needs a continuous log's channel fit")
    fig = Figure(figsize=(11, 6.5), layout="constrained")
    top, bottom = fig.subplots(2, 1)
    top.plot(fit.travel_m, fit.residual_db, ".", markersize=1.5, alpha=0.4, color="tab:blue",
             label="residuals")
    top.axhline(0.0, color="black", linewidth=0.8)
    for k in (-1, 1):
        top.axhline(k * fit.sigma_db, color="tab:red", linestyle="--", linewidth=0.8,
                    label="± sigma" if k == 1 else None)
    top.set_xlabel("travel along the path (m)")
    top.set_ylabel(f"RSSI residual ({_unit(replay)})")
    top.grid(True, alpha=0.3)
    top.legend(fontsize=8, loc="upper right")
    bottom.plot(fit.lags_m, fit.autocorrelation, color="tab:blue", label="autocorrelation")
    if np.isfinite(fit.decorrelation_m):
        bottom.plot(fit.lags_m, fit.correlated_share * np.exp(-fit.lags_m / fit.decorrelation_m),
                    color="tab:red", linestyle="--",
                    label=f"fit {fit.correlated_share:.2f} exp(-lag / {fit.decorrelation_m:.1f} m)")
    bottom.axhline(0.0, color="black", linewidth=0.8)
    bottom.set_xlabel("lag along the path (m)")
    bottom.set_ylabel("autocorrelation")
    bottom.grid(True, alpha=0.3)
    bottom.legend(fontsize=8)
    fig.suptitle(f"{replay.log.path.name}: channel fit residuals, A {fit.a_db:.1f} dB at 1 m, "
                 f"n {fit.exponent:.2f}, sigma {fit.sigma_db:.1f} dB")
    return fig


def comparison_figure(replays: list[Replay]) -> Figure:
    """Several logs side by side: each log's primary error (true, else predicted; metres)
    against flight distance (metres), with theta."""
    fig = Figure(figsize=(9, 4.5), layout="constrained")
    ax = fig.add_subplot()
    for replay in replays:
        curve, source = error_curve(replay, replay.primary)
        ax.plot(replay.flight_distance_m, curve, linewidth=1.2,
                label=f"{replay.log.path.name} {replay.primary.name} ({source})")
    theta = replays[0].mission.localization.threshold_m
    ax.axhline(theta, color="black", linestyle="--", linewidth=0.8, label="theta")
    ax.set_yscale("log")
    ax.set_xlabel("flight distance (m)")
    ax.set_ylabel("error (m)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title("logs compared: primary strategy error vs flight distance")
    return fig


FIGURES = {"error_vs_distance": error_figure, "map": map_figure, "rssi_vs_distance": rssi_figure}
"""Every figure of a flight, by file stem."""
CHANNEL_FIGURES = {"channel_residuals": residual_figure}
"""The figures of a continuous log's channel fit, by file stem."""


def write_figures(replay: Replay, out_dir: Path) -> dict[str, Path]:
    """Save every figure (and with a channel fit, its figures) as ``out_dir/STEM.png``;
    returns the paths by stem."""
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = {}
    figures = FIGURES if replay.channel_fit is None else {**FIGURES, **CHANNEL_FIGURES}
    for stem, draw in figures.items():
        path = out_dir / f"{stem}.png"
        draw(replay).savefig(path, dpi=110)
        paths[stem] = path
    return paths
