"""Weighted linear least squares (WLLS) over every anchor so far, and the straight-row fix.

Rows. Expanding anchor k's circle (eq. 4, target altitude known) without subtracting a reference
row keeps the rows' errors independent: with (u, v) the target's horizontal offset from a fixed
origin o (the first anchor), a_k the anchor's, and R = u^2 + v^2 treated as a third unknown,

    [-2 a_k,u, -2 a_k,v, 1] . [u, v, R] = h_k^2 - |a_k|^2,   h_k^2 = rho_k^2 - (z_t - z_k)^2.

Weights. Under log-normal shadowing rho_k = d_k exp(-beta n_k) with beta = sigma ln 10 /
(10 alpha), so Var(rho_k^2) ~ (2 beta d_k^2)^2: the rows are weighted by 1 / rho_k^4, the
measured range standing in for the unknown d_k (the constant 4 beta^2 cancels). The normal
equations are running sums, so an update costs the same at N = 10 and N = 10,000.

Straight row. While the anchors lie on a line (spread below ``min_anchor_spread_m``) the target
is mirror-ambiguous across it. With the survey area known (``SolverOptions.area``), the along-line
position s and squared cross-line distance q follow from the linear fit
rho_hk^2 - s_k^2 = -2 s_k s + (s^2 + q), and of the two mirror points the one inside the area is
the fix (both inside: no fix). A fix outside the area is moved to its nearest point inside.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from companion.localization.fix import BatchFix, NoFix, SolverOptions
from companion.localization.lls import horizontal_range_sq_m2

FloatArray = npt.NDArray[np.float64]


class WeightedSums:
    """Running weighted normal equations of the rows above, per batch element."""

    def __init__(self, batch_shape: tuple[int, ...], target_up_m: npt.ArrayLike) -> None:
        self._z_t = np.broadcast_to(np.asarray(target_up_m, dtype=float), batch_shape)
        self._origin: FloatArray | None = None
        self._normal = np.zeros((*batch_shape, 3, 3))
        self._rhs = np.zeros((*batch_shape, 3))
        self._scatter = np.zeros((3, 3))  # unweighted n, sum a, sum a a^T as a 3x3 moment
        self._read_scatter = np.zeros((*batch_shape, 3, 3))  # the same over anchors read
        self._count = np.zeros(batch_shape)

    def add(self, anchor_enu_m: FloatArray, range_m: FloatArray) -> None:
        """One anchor (3,) shared by the batch and its ranges (...); NaN is left out."""
        if self._origin is None:
            self._origin = np.asarray(anchor_enu_m[:2], dtype=float)
        a = np.asarray(anchor_enu_m[:2], dtype=float) - self._origin
        has = ~np.isnan(range_m)
        rho = np.where(has, range_m, 1.0)
        weight = np.where(has, 1.0 / np.maximum(rho, 1e-3) ** 4, 0.0)
        row = np.array([-2.0 * a[0], -2.0 * a[1], 1.0])
        b = horizontal_range_sq_m2(rho, anchor_enu_m[2], self._z_t) - float(a @ a)
        self._normal += weight[..., None, None] * np.outer(row, row)
        self._rhs += (weight * b)[..., None] * row
        moment = np.array([1.0, a[0], a[1]])
        self._scatter += np.outer(moment, moment)
        self._read_scatter += has[..., None, None] * np.outer(moment, moment)
        self._count += has

    def spread_m(self) -> float:
        """RMS distance of the anchors from their best-fit line (horizontal), metres."""
        return float(line_spread_moments_m(self._scatter))

    def locate(self, options: SolverOptions) -> BatchFix:
        """The weighted fix (..., 3) at the known altitude, clipped into ``options.area``."""
        batch = self._count.shape
        spread = np.full(batch, self.spread_m())
        if self._origin is None:
            return _void(batch, NoFix.TOO_FEW_ANCHORS, spread)
        # the anchors with a reading must spread off a line too (lost readings can leave a line)
        read_off_line = line_spread_moments_m(self._read_scatter) >= options.min_anchor_spread_m
        well_posed = (spread >= options.min_anchor_spread_m) & (self._count >= 3) & read_off_line
        safe = np.where(well_posed[..., None, None], self._normal, np.eye(3))
        solution = np.linalg.solve(safe, self._rhs[..., None])[..., 0]
        east = solution[..., 0] + self._origin[0]
        north = solution[..., 1] + self._origin[1]
        position = np.stack([east, north, np.array(self._z_t)], axis=-1)
        if options.area is not None:
            position = options.area.clip(position)
        reason = np.where(self._count < 3, NoFix.TOO_FEW_ANCHORS,
                          np.where(spread >= options.min_anchor_spread_m,
                                   NoFix.MISSING_READING, NoFix.COLLINEAR))
        no_fix = np.where(well_posed, NoFix.FIX, reason).astype(np.int64)
        position = np.where(well_posed[..., None], position, np.nan)
        return BatchFix(position, no_fix, spread)


def straight_row_fix(anchors_enu_m: FloatArray, ranges_m: FloatArray, target_up_m: npt.ArrayLike,
                     options: SolverOptions) -> BatchFix:
    """The fix of anchors (S, 3) on one line with ranges (..., S), by the area (see above).

    No fix without an area, with fewer than three readings, or where both mirror points lie
    inside the area.
    """
    batch = ranges_m.shape[:-1]
    z_t = np.broadcast_to(np.asarray(target_up_m, dtype=float), batch)
    xy = anchors_enu_m[:, :2]
    centre = xy.mean(axis=0)
    _, vectors = np.linalg.eigh(np.cov((xy - centre).T) if len(xy) > 1 else np.eye(2))
    along, normal = vectors[:, 1], np.array([-vectors[1, 1], vectors[0, 1]])
    s_k = (xy - centre) @ along
    has = ~np.isnan(ranges_m)
    count = has.sum(axis=-1)
    if options.area is None or np.ptp(s_k) < options.min_anchor_spread_m:
        return _void(batch, NoFix.COLLINEAR, np.zeros(batch))
    rho = np.where(has, ranges_m, 1.0)
    weight = np.where(has, 1.0 / np.maximum(rho, 1e-3) ** 4, 0.0)
    h_sq = horizontal_range_sq_m2(rho, anchors_enu_m[:, 2], z_t[..., None])
    # weighted fit of  h_k^2 - s_k^2 = [-2 s_k, 1] . [s, s^2 + q]
    b = h_sq - s_k**2
    m00 = (weight * 4 * s_k**2).sum(-1)
    m01 = (weight * -2 * s_k).sum(-1)
    m11 = weight.sum(-1)
    r0 = (weight * -2 * s_k * b).sum(-1)
    r1 = (weight * b).sum(-1)
    det = m00 * m11 - m01**2
    ok = (count >= 3) & (det > 1e-12 * np.maximum(m00 * m11, 1e-300))
    det = np.where(ok, det, 1.0)
    s = (m11 * r0 - m01 * r1) / det
    offset = np.sqrt(np.maximum((m00 * r1 - m01 * r0) / det - s**2, 0.0))
    foot = centre + s[..., None] * along
    sides = [foot + sign * offset[..., None] * normal for sign in (1.0, -1.0)]
    inside = [options.area.contains(p) for p in sides]
    on_line = offset < options.min_anchor_spread_m
    pick_first = inside[0] & (~inside[1] | on_line)
    resolved = ok & (inside[0] ^ inside[1] | (on_line & (inside[0] | inside[1])))
    xy_fix = np.where(pick_first[..., None], sides[0], sides[1])
    position = np.concatenate([xy_fix, z_t[..., None]], axis=-1)
    no_fix = np.where(resolved, NoFix.FIX, np.where(count < 3, NoFix.TOO_FEW_ANCHORS,
                                                    NoFix.COLLINEAR)).astype(np.int64)
    return BatchFix(np.where(resolved[..., None], position, np.nan), no_fix, np.zeros(batch))


def line_spread_moments_m(scatter: FloatArray) -> FloatArray:
    """RMS distance from their best-fit line (...), metres, of anchors given by their moments
    (..., 3, 3) [n, sum a; sum a, sum a a^T] (a horizontal, about any origin); 0 for fewer
    than two."""
    n = scatter[..., 0, 0]
    safe_n = np.maximum(n, 1.0)
    mean = scatter[..., 0, 1:] / safe_n[..., None]
    centred = (scatter[..., 1:, 1:] / safe_n[..., None, None]
               - mean[..., :, None] * mean[..., None, :])
    # the smaller eigenvalue of the symmetric 2 x 2 covariance
    half_trace = (centred[..., 0, 0] + centred[..., 1, 1]) / 2
    gap = np.hypot((centred[..., 0, 0] - centred[..., 1, 1]) / 2, centred[..., 0, 1])
    return np.where(n >= 2, np.sqrt(np.maximum(half_trace - gap, 0.0)), 0.0)


def _void(batch: tuple[int, ...], reason: NoFix, spread: FloatArray) -> BatchFix:
    """No fix anywhere in the batch, for one reason."""
    return BatchFix(np.full((*batch, 3), np.nan), np.full(batch, int(reason), dtype=np.int64),
                    spread)
