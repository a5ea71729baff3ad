"""PNG figures of a replayed flight, drawn with matplotlib's object API (no pyplot state).

Each ``*_figure`` function returns a :class:`~matplotlib.figure.Figure` whose artists carry
labels (``trajectory``, ``measurements``, ``truth``, ...) so they can be inspected before
saving; :func:`write_figures` saves them. Axes are ENU metres about the log's origin.
"""

from __future__ import annotations

import math
import textwrap
from pathlib import Path

import numpy as np
import numpy.typing as npt
from matplotlib import colormaps
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.patches import Circle, Ellipse
from matplotlib.ticker import FormatStrFormatter
from mpl_toolkits.axes_grid1.anchored_artists import AnchoredSizeBar

from companion.analysis.replay import EstimatorTrack, Replay
from companion.analysis.summary import error_curve, replay_result
from companion.analysis.uncertainty import ellipse_axes
from companion.calibrate import PathLossFit, fit_path_loss
from companion.errors import ConfigError
from companion.geo import enu_to_wgs84
from companion.localization import REFERENCES, STRATEGIES
from companion.localization.metrics import FloatArray
from companion.localization.strategies import PAPER_STRATEGIES
from companion.mission import area_corners_enu_m
from companion.result import state_text

STRATEGY_COLOURS = colormaps["tab20"]
"""One colour per registered strategy (up to 20)."""
ELLIPSE_SIGMAS = math.sqrt(5.991)
"""Each final estimate's ellipse is its stated 95 % region: the covariance behind its 95 %
radius (ML-CH's own, or the posterior's) at sqrt(chi^2_2(0.95)) = 2.45 standard deviations."""


def headline_tracks(replay: Replay) -> set[str]:
    """The tracks the first error figure shows (by name): the primary, the paper's best (of
    its eight, the lowest final error, true else predicted, of either reference) and every
    estimator beyond the paper; the rest go to the second figure."""
    def final(track: EstimatorTrack) -> float:
        curve, _ = error_curve(replay, track)
        last = curve[np.isfinite(curve)]
        return float(last[-1]) if len(last) else math.inf

    paper = [t for t in replay.tracks if t.strategy in PAPER_STRATEGIES]
    shown = {replay.primary.name}
    shown |= {t.name for t in replay.tracks if t.strategy not in PAPER_STRATEGIES}
    if paper:
        shown.add(min(paper, key=final).name)
    return shown


def _error_axes(replay: Replay, tracks: list[EstimatorTrack], title: str) -> Figure:
    """Error against flight distance (metres), one panel per reference, a line per track:
    the true error (solid) where the truth is known, else the predicted one (dashed, labelled
    as a prediction: for most strategies the CRLB, a floor)."""
    fig = Figure(figsize=(11, 4.5), layout="constrained")
    axes = fig.subplots(1, len(REFERENCES), sharey=True)
    theta = replay.mission.localization.threshold_m
    source = "truth" if replay.truth_enu_m is not None else "predicted"
    for ax, reference in zip(axes, REFERENCES, strict=True):
        for track in tracks:
            if track.reference != reference:
                continue
            curve, source = error_curve(replay, track)
            kind = "true" if source == "truth" else "predicted"
            primary = " (primary)" if track.primary else ""
            ax.plot(replay.flight_distance_m, curve, label=f"{track.strategy}{primary}, {kind}",
                    linewidth=2.0 if track.primary else 1.2,
                    linestyle="-" if source == "truth" else "--",
                    color=STRATEGY_COLOURS(list(STRATEGIES).index(track.strategy) % 20))
        ax.axhline(theta, color="black", linestyle=":", linewidth=0.8, label="theta")
        ax.set_yscale("log")
        ax.set_title(f"{reference}")
        ax.set_xlabel("flight distance (m)")
        ax.grid(True, which="both", alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=7, ncols=2)
    label = ("true error (m)" if source == "truth"
             else "predicted error (m; the CRLB is a floor, not an error bar)")
    axes[0].set_ylabel(label)
    fig.suptitle(f"{replay.log.path.name}: {title}")
    return fig


def error_figure(replay: Replay) -> Figure:
    """The primary, the paper's best and the estimators beyond the paper: error (true, else
    predicted; metres) against flight distance (metres), with theta."""
    shown = headline_tracks(replay)
    return _error_axes(replay, [t for t in replay.tracks if t.name in shown],
                       "the primary, the paper's best and the estimators")


def other_errors_figure(replay: Replay) -> Figure:
    """Every other strategy of the paper, as :func:`error_figure`."""
    shown = headline_tracks(replay)
    return _error_axes(replay, [t for t in replay.tracks if t.name not in shown],
                       "the paper's other strategies")


def _scale_length_m(span_m: float) -> float:
    """A round scale-bar length (1, 2 or 5 x 10^k metres) near a fifth of ``span_m``."""
    target = max(span_m / 5, 1e-3)
    power = 10 ** np.floor(np.log10(target))
    return float(max(s * power for s in (1, 2, 5) if s * power <= target))


def map_figure(replay: Replay) -> Figure:
    """The flight on ENU axes (metres, with latitude and longitude on the opposite axes): the
    survey area, trajectory, measurements coloured by RSSI (dBm), the primary estimate over
    time and its final position labelled, the result's 95 % circle (the radius the console
    and the report state; none where the region is not bounded, which the map then says),
    every final estimate's stated 95 % ellipse, the truth where known, the channel fit's
    position of a continuous log, and a scale bar. The view frames the survey, the anchors,
    the primary's result, the truth and the channel fit; estimates and ellipses beyond it are
    cut off and said so."""
    fig = Figure(figsize=(8.5, 8), layout="constrained")
    ax = fig.add_subplot()
    a = replay.anchors_enu_m
    corners = area_corners_enu_m(replay.mission.survey.area())
    ring = np.vstack([corners, corners[:1]])
    ax.plot(ring[:, 0], ring[:, 1], color="tab:green", linewidth=1.0, linestyle="--",
            label="survey area", zorder=1)
    ax.plot(a[:, 0], a[:, 1], color="0.6", linewidth=0.8, label="trajectory", zorder=1)
    points = ax.scatter(a[:, 0], a[:, 1], c=replay.rssi_dbm, cmap="viridis", s=22,
                        label="measurements", zorder=2)
    fig.colorbar(points, ax=ax, label=f"RSSI ({_unit(replay)})", shrink=0.8)
    primary = replay.primary
    track = primary.estimate_enu_m
    ax.plot(track[:, 0], track[:, 1], color="tab:red", linewidth=0.8, marker=".",
            markersize=3, label=f"{primary.name} over time", zorder=3)
    finals = np.array([t.estimate_enu_m[-1] for t in replay.tracks])
    ax.scatter(finals[:, 0], finals[:, 1], marker="x", color="black", s=30,
               label="final estimates", zorder=4)
    ellipses = []
    for t in replay.tracks:
        final, cov = t.estimate_enu_m[-1], t.covariance_m2[-1]
        if not np.isfinite(final).all() or not np.isfinite(cov).all():
            continue
        width, height, angle = ellipse_axes(cov, ELLIPSE_SIGMAS)
        ellipses.append((t.name, final, max(width, height)))
        ax.add_patch(Ellipse((final[0], final[1]), width, height, angle=angle, fill=False,
                             edgecolor="black", linewidth=0.6, alpha=0.6, gid=t.name))
    result = replay_result(replay)
    if result.radius_95_m is not None and result.east_m is not None:
        ax.add_patch(Circle((result.east_m, result.north_m or 0.0), result.radius_95_m,
                            fill=False, edgecolor="tab:red", linewidth=1.2, gid="result_circle",
                            label=f"result's 95 % circle ({result.radius_source})", zorder=4))
    shown = [a[:, :2], corners]
    if np.isfinite(track[-1]).all() and result.state != "implausible":
        shown.append(track[-1][None, :2])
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
    lo, hi = lo - margin, hi + margin
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    _label_finals(ax, replay, lo, hi)
    view = float(np.max(hi - lo))
    wide = [name for name, _, size in ellipses if size > view]
    outside = [t.name for t in replay.tracks if np.isfinite(t.estimate_enu_m[-1]).all()
               and not _within(t.estimate_enu_m[-1], lo, hi)]
    notes = []
    if result.radius_95_m is None and result.state not in ("no_fix", "converging", "held"):
        notes.append(f"result: 95 % region not bounded ({state_text(result)})")
    if wide:
        notes.append(f"ellipses wider than the view (cut): {', '.join(wide)}")
    if outside:
        notes.append(f"final estimates outside the view: {', '.join(outside)}")
    if notes:
        wrapped = "\n".join(textwrap.fill(n, 70, break_on_hyphens=False) for n in notes)
        note = ax.text(0.01, 0.01, wrapped,
                       transform=ax.transAxes, fontsize=6.5, va="bottom", ha="left",
                       gid="clipped", bbox={"facecolor": "white", "alpha": 0.8,
                                            "edgecolor": "0.7"})
        note.set_in_layout(False)  # inside the axes: the layout need not make room for it
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    _geodetic_axes(ax, replay)
    ax.grid(True, alpha=0.3)
    ax.legend(loc="upper left", fontsize=8)
    span = float(max(np.ptp(a[:, 0]), np.ptp(a[:, 1]), 1.0))
    length = _scale_length_m(span)
    ax.add_artist(AnchoredSizeBar(ax.transData, length, f"{length:g} m", "lower right",
                                  frameon=True, size_vertical=span / 200))
    ax.set_title(f"{replay.log.path.name}: map (ENU about the origin, "
                 f"ellipses: each estimator's stated 95 % region)")
    return fig


def _within(point: FloatArray, lo: FloatArray, hi: FloatArray) -> bool:
    return bool(lo[0] <= point[0] <= hi[0] and lo[1] <= point[1] <= hi[1])


def _label_finals(ax: Axes, replay: Replay, lo: FloatArray, hi: FloatArray) -> None:
    """Name every final estimate inside the view, the primary's as the result, each label
    once (estimates within 2 % of the view of one already labelled share its label)."""
    placed: list[tuple[FloatArray, list[str]]] = []
    near = 0.02 * float(np.max(hi - lo))
    for t in sorted(replay.tracks, key=lambda t: not t.primary):
        final = t.estimate_enu_m[-1]
        if not np.isfinite(final).all() or not _within(final, lo, hi):
            continue
        name = f"{t.name} (result)" if t.primary else t.name
        for at, names in placed:
            if float(np.hypot(*(at[:2] - final[:2]))) < near:
                names.append(name)
                break
        else:
            placed.append((final, [name]))
    for at, names in placed:
        label = ax.annotate(", ".join(names), (at[0], at[1]), xytext=(4, 4),
                            textcoords="offset points", fontsize=6.5, gid="final label")
        label.set_in_layout(False)


def _geodetic_axes(ax: Axes, replay: Replay) -> None:
    """Latitude and longitude (degrees WGS84) on the top and right axes, beside the metres
    (the local tangent plane's scale at the origin: within centimetres over a survey)."""
    origin = replay.origin
    lat0, lon0 = origin.lat_deg, origin.lon_deg
    east_deg = float(enu_to_wgs84([1.0, 0.0, 0.0], origin)[1] - lon0)
    north_deg = float(enu_to_wgs84([0.0, 1.0, 0.0], origin)[0] - lat0)

    def to_lon(east: npt.ArrayLike) -> FloatArray:
        return lon0 + np.asarray(east, dtype=float) * east_deg

    def to_east(lon: npt.ArrayLike) -> FloatArray:
        return (np.asarray(lon, dtype=float) - lon0) / east_deg

    def to_lat(north: npt.ArrayLike) -> FloatArray:
        return lat0 + np.asarray(north, dtype=float) * north_deg

    def to_north(lat: npt.ArrayLike) -> FloatArray:
        return (np.asarray(lat, dtype=float) - lat0) / north_deg

    top = ax.secondary_xaxis("top", functions=(to_lon, to_east))
    right = ax.secondary_yaxis("right", functions=(to_lat, to_north))
    top.set_xlabel("longitude (deg)")
    right.set_ylabel("latitude (deg)")
    for axis in (top.xaxis, right.yaxis):
        axis.set_major_formatter(FormatStrFormatter("%.5f"))
        axis.set_tick_params(labelsize=7)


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


FIGURES = {"map": map_figure, "error_vs_distance": error_figure,
           "error_vs_distance_others": other_errors_figure, "rssi_vs_distance": rssi_figure}
"""Every figure of a flight, by file stem, in the report's order (the map first)."""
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
