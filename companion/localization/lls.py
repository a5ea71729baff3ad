"""Linear least squares (LLS) localization: the paper's eqs. (4)-(8) and relative residual (10).

Positions are local ENU metres (east, north, up), ranges metres. Every function is vectorised
over leading batch axes ``...`` (trials, targets) and works for a single estimate too.

Linearisation. Subtracting the reference anchor r's circle equation (eq. 4) from the others
gives one linear row per anchor k of the set (eqs. 5-7)::

    A_k = 2 (p_k - p_r),   b_k = q_k - q_r,   q_k = |p_k|^2 - rho_k^2

(lambda = |p_r|^2 of eq. 7 is folded into q_r) and ``l = (A^T A)^-1 A^T b`` (eq. 8). We solve
for the offset ``delta = l - p_r`` from the reference, which is the same estimate, better
conditioned: ``A delta = b' = b - A p_r`` with b'_k = |p_k - p_r|^2 - rho_k^2 + rho_r^2. The
reference's own row is 0 = 0, so sums may run over the whole set. The normal equations of any
reference follow from running sums of the set (:class:`RunningSums`), which keeps LLS-CUM's
update O(1) even with DRL's moving reference.

Flat trajectories. When every anchor flies at one altitude the z column of A is zero and the 3D
system is rank deficient. The default solves (east, north) with the target altitude known, from
horizontal ranges h_k^2 = rho_k^2 - (z_t - z_k)^2 clipped at 0, and uses the 3D system only
where the anchors' 3D spread is at least ``min_anchor_spread_m`` and at least a tenth of their
widest spread (``MAX_SPREAD_RATIO_3D``).

Degenerate geometry. The spread of a set is sqrt(lambda_min / S) of M = sum (p_k - p_r)(p_k -
p_r)^T = A^T A / 4, roughly the RMS distance of the anchors from a line. Below
``min_anchor_spread_m`` (collinear anchors: the cross-track coordinate is undetermined and the
ranges are mirror-ambiguous across the track) the default reports ``NoFix.COLLINEAR``.
``degenerate="min_norm"`` is the paper-literal alternative kept for reproduction: eq. (8)
through the pseudo-inverse about the reference anchor, which leaves the estimate on the
anchors' line.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from companion.localization.fix import BatchFix, FloatArray, IntArray, NoFix, SolverOptions

Columns = list[FloatArray]
"""A vector per batch element stored as one array per coordinate (east, north[, up])."""

MAX_SPREAD_RATIO_3D = 10.0
"""The 3D system is used only where the anchors spread at least a tenth as much vertically (in
their thinnest direction) as horizontally (in their widest)."""


def horizontal_range_sq_m2(
    range_m: npt.ArrayLike, anchor_up_m: npt.ArrayLike, target_up_m: npt.ArrayLike
) -> FloatArray:
    """Eq. (4) with the target altitude known: h^2 = rho^2 - (z_t - z_k)^2, clipped at 0 (m^2)."""
    rho = np.asarray(range_m, dtype=float)
    dz = np.asarray(anchor_up_m, dtype=float) - np.asarray(target_up_m, dtype=float)
    return np.maximum(rho**2 - dz**2, 0.0)


def needs_3d(anchor_up_m: npt.ArrayLike, options: SolverOptions) -> bool:
    """Whether the anchors' altitudes spread enough for the 3D system of eq. (6) to be tried."""
    up = np.asarray(anchor_up_m, dtype=float)
    return up.size > 0 and float(np.ptp(up)) >= options.min_anchor_spread_m


def locate_set(
    anchors_enu_m: FloatArray,
    ranges_m: FloatArray,
    reference: IntArray,
    target_up_m: npt.ArrayLike,
    options: SolverOptions,
    with_residual: bool = True,
) -> tuple[BatchFix, FloatArray | None]:
    """LLS on a small anchor set per batch element (eqs. 4-8) and its relative residual (eq. 10).

    ``anchors_enu_m`` is (S, 3) shared by the batch or (..., S, 3); ``ranges_m`` (..., S) holds
    NaN for a missing reading, which voids the set's fix; ``reference`` (...) indexes the set.
    The residual (None unless ``with_residual``) is +inf where there is no fix, so that a set
    with a fix wins any comparison.
    """
    batch = ranges_m.shape[:-1]
    z_t = np.broadcast_to(np.asarray(target_up_m, dtype=float), batch)
    ref = np.asarray(reference)  # 0-d when shared by the batch: M is then computed once
    # one (S, ...) array per coordinate; shared anchors broadcast as (S, 1, ..., 1)
    if anchors_enu_m.ndim == 2:
        cols = [anchors_enu_m[:, d].reshape((-1,) + (1,) * len(batch)) for d in range(3)]
    else:
        cols = [np.moveaxis(anchors_enu_m[..., d], -1, 0) for d in range(3)]
    rho = np.moveaxis(ranges_m, -1, 0)
    missing = np.isnan(rho).any(axis=0)
    rho = np.where(np.isnan(rho), 0.0, rho)
    ref_enu = [pick(ref, c) for c in cols]
    h_sq = horizontal_range_sq_m2(rho, cols[2], z_t)
    system = _LinearSystem.of_rows(cols[:2], h_sq, ref_enu[:2], pick(ref, h_sq))
    delta, no_fix, spread = _solve(system, options)
    residual = system.relative_residual(delta, ref_enu[:2]) if with_residual else None
    position = [r + d for r, d in zip(ref_enu[:2], delta, strict=True)]
    position.append(z_t)
    if needs_3d(anchors_enu_m[..., 2], options):
        system3 = _LinearSystem.of_rows(cols, rho**2, ref_enu, pick(ref, rho**2))
        delta3, no_fix3, spread3 = _solve(system3, _strict(options))
        use_3d = (no_fix3 == NoFix.FIX) & _well_conditioned_3d(system3)
        position = [np.where(use_3d, r + d, p) for r, d, p in zip(ref_enu, delta3, position,
                                                                 strict=True)]
        if residual is not None:
            residual = np.where(use_3d, system3.relative_residual(delta3, ref_enu), residual)
        no_fix = np.where(use_3d, NoFix.FIX, no_fix)
        spread = np.where(use_3d, spread3, spread)
    no_fix = np.where(missing, NoFix.MISSING_READING, no_fix).astype(np.int64)
    fix = _batch_fix(position, np.broadcast_to(no_fix, batch), np.broadcast_to(spread, batch))
    if residual is None:
        return fix, None
    return fix, np.where(fix.ok & np.isfinite(residual), residual, np.inf)


class RunningSums:
    """Sufficient statistics of a growing anchor set, for LLS on every anchor so far (LLS-CUM).

    Per batch element it keeps n, sum p, sum p p^T, sum q and sum p q with q = |p|^2 - rho^2,
    both for the horizontal system (known target altitude) and the 3D one. :meth:`add` costs the
    same whatever the number of anchors; :meth:`locate` solves for any reference anchor.
    """

    def __init__(self, batch_shape: tuple[int, ...], target_up_m: npt.ArrayLike) -> None:
        self._z_t = np.broadcast_to(np.asarray(target_up_m, dtype=float), batch_shape)
        self._flat = _Sums(2, batch_shape)
        self._full = _Sums(3, batch_shape)
        self._up_m = (np.inf, -np.inf)

    def add(self, anchor_enu_m: FloatArray, range_m: FloatArray) -> None:
        """Add one anchor (3,) shared by the batch with its ranges (...); NaN is left out."""
        weight = (~np.isnan(range_m)).astype(float)
        rho = np.where(weight > 0, range_m, 0.0)
        p = [float(c) for c in anchor_enu_m]
        self._flat.add(p[:2], horizontal_range_sq_m2(rho, p[2], self._z_t), weight)
        self._full.add(p, rho**2, weight)
        self._up_m = (min(self._up_m[0], p[2]), max(self._up_m[1], p[2]))

    def locate(
        self, ref_enu_m: FloatArray, ref_range_m: FloatArray, options: SolverOptions
    ) -> BatchFix:
        """Eq. (8) over every anchor added, about the reference anchor (..., 3) with its range."""
        ref = [ref_enu_m[..., d] for d in range(3)]
        h_sq = horizontal_range_sq_m2(ref_range_m, ref[2], self._z_t)
        delta, no_fix, spread = _solve(self._flat.about(ref[:2], h_sq), options)
        position = [r + d for r, d in zip(ref[:2], delta, strict=True)]
        position.append(self._z_t)
        if needs_3d(np.array(self._up_m), options):
            system3 = self._full.about(ref, ref_range_m**2)
            delta3, no_fix3, spread3 = _solve(system3, _strict(options))
            use_3d = (no_fix3 == NoFix.FIX) & _well_conditioned_3d(system3)
            position = [np.where(use_3d, r + d, p) for r, d, p in zip(ref, delta3, position,
                                                                     strict=True)]
            no_fix = np.where(use_3d, NoFix.FIX, no_fix)
            spread = np.where(use_3d, spread3, spread)
        return _batch_fix(position, no_fix, spread)


@dataclass
class _LinearSystem:
    """Normal equations of eq. (8) about the reference: M = A^T A / 4, w = A^T b' / 2.

    ``offset_sum`` is sum (p_k - p_r), which turns M into the centroid scatter for the spread.

    ``rows`` keeps the per-anchor (p_k - p_r, b'_k) when the set is small, for eq. (10).
    """

    m: list[Columns]
    w: Columns
    n: FloatArray
    offset_sum: Columns
    rows: list[tuple[Columns, FloatArray]]

    @staticmethod
    def of_rows(
        cols: list[FloatArray], rho_sq: FloatArray, ref: Columns, rho_sq_ref: FloatArray
    ) -> _LinearSystem:
        """From anchors ``cols`` (one (S, ...) array per coordinate), squared ranges (S, ...)
        and the reference anchor's position and squared range."""
        dims, size = len(cols), rho_sq.shape[0]
        m: list[Columns] = [[np.zeros(()) for _ in range(dims)] for _ in range(dims)]
        w: Columns = [np.zeros(()) for _ in range(dims)]
        offset_sum: Columns = [np.zeros(()) for _ in range(dims)]
        rows = []
        for k in range(size):
            dk = [cols[d][k] - ref[d] for d in range(dims)]  # rows of A / 2       (eq. 6)
            b_k = sum(x * x for x in dk) - rho_sq[k] + rho_sq_ref  # b'_k          (eq. 7)
            for d in range(dims):
                w[d] = w[d] + dk[d] * b_k
                offset_sum[d] = offset_sum[d] + dk[d]
                for e in range(d, dims):
                    m[d][e] = m[d][e] + dk[d] * dk[e]
            rows.append((dk, b_k))
        return _LinearSystem(m, w, np.asarray(float(size)), offset_sum, rows)

    def relative_residual(self, delta: Columns, ref: Columns) -> FloatArray:
        """Eq. (10) with L1 norms: ||b - A l|| / ||b||, b of eq. (7) in the mission's ENU frame."""
        num: FloatArray | float = 0.0
        den: FloatArray | float = 0.0
        for dk, b_k in self.rows:
            num = num + np.abs(b_k - 2.0 * sum(x * y for x, y in zip(dk, delta, strict=True)))
            den = den + np.abs(b_k + 2.0 * sum(x * y for x, y in zip(dk, ref, strict=True)))
        return np.asarray(num / np.where(np.asarray(den) > 0, den, 1.0), dtype=float)


class _Sums:
    """Running sums n, s_d, s_de, s_q, s_dq of one system (2D or 3D), one array per entry."""

    def __init__(self, dims: int, batch_shape: tuple[int, ...]) -> None:
        def zero() -> FloatArray:
            return np.zeros(batch_shape)

        self.dims = dims
        self.n, self.q = zero(), zero()
        self.p = [zero() for _ in range(dims)]
        self.pq = [zero() for _ in range(dims)]
        self.pp = [[zero() for _ in range(dims)] for _ in range(dims)]

    def add(self, p: list[float], rho_sq: FloatArray, weight: FloatArray) -> None:
        """Add anchor ``p`` with squared ranges (...) where ``weight`` is 1."""
        q = weight * (sum(x * x for x in p) - rho_sq)
        self.n = self.n + weight
        self.q = self.q + q
        for d in range(self.dims):
            self.p[d] = self.p[d] + weight * p[d]
            self.pq[d] = self.pq[d] + q * p[d]
            for e in range(d, self.dims):
                self.pp[d][e] = self.pp[d][e] + weight * (p[d] * p[e])

    def about(self, ref: Columns, rho_sq_ref: FloatArray) -> _LinearSystem:
        """The normal equations about reference ``ref`` with squared range ``rho_sq_ref``."""
        dims, n = self.dims, self.n
        q_ref = sum(x * x for x in ref) - rho_sq_ref
        m = [[np.zeros(n.shape) for _ in range(dims)] for _ in range(dims)]
        for d in range(dims):
            for e in range(d, dims):
                # M_de = sum (p_kd - p_rd)(p_ke - p_re)                           (eq. 6)
                m[d][e] = (self.pp[d][e] - ref[d] * self.p[e] - ref[e] * self.p[d]
                           + n * ref[d] * ref[e])
        w = []
        for d in range(dims):
            # sum (p_kd - p_rd)(q_k - q_r), then b' = b - A p_r                   (eqs. 6, 7)
            wd = self.pq[d] - ref[d] * self.q - q_ref * self.p[d] + n * ref[d] * q_ref
            w.append(wd - 2.0 * sum(ref[e] * _sym(m, d, e) for e in range(dims)))
        offset_sum = [self.p[d] - n * ref[d] for d in range(dims)]
        return _LinearSystem(m, w, n, offset_sum, [])


def _solve(system: _LinearSystem, options: SolverOptions) -> tuple[Columns, IntArray, FloatArray]:
    """Eq. (8): delta = (A^T A)^-1 A^T b' = M^-1 w / 2, with the geometry checks.

    Returns delta (one array per coordinate, NaN without a fix), the no-fix reason and the
    spread in metres.
    """
    dims, n = len(system.w), system.n
    half_w = [0.5 * x for x in system.w]
    # scatter about the anchors' centroid, M - (sum of offsets)(sum of offsets)^T / n
    inv_n = 1.0 / np.maximum(n, 1.0)
    centred = [[_sym(system.m, d, e) - system.offset_sum[d] * system.offset_sum[e] * inv_n
                for e in range(dims)] for d in range(dims)]
    if dims == 2:
        a, b, c = system.m[0][0], system.m[0][1], system.m[1][1]
        eig_max = _eig_sym2(a, b, c)[1]
        spread_eig, spread_max = _eig_sym2(centred[0][0], centred[0][1], centred[1][1])
        det = a * c - b * b
        det = np.where(det > 0, det, 1.0)
        delta = [(c * half_w[0] - b * half_w[1]) / det, (a * half_w[1] - b * half_w[0]) / det]
    else:
        mat = _stack_rows([[_sym(system.m, d, e) for e in range(dims)] for d in range(dims)])
        eig, vec = np.linalg.eigh(mat)
        eig_max = eig[..., -1]
        spread_all = np.asarray(np.linalg.eigvalsh(_stack_rows(centred)), dtype=np.float64)
        spread_eig, spread_max = spread_all[..., 0], spread_all[..., -1]
        solvable = eig[..., 0] > 1e-9 * np.maximum(eig_max, 1e-300)
        safe = np.where(solvable[..., None, None], mat, np.eye(dims))
        sol = np.linalg.solve(safe, np.stack(np.broadcast_arrays(*half_w), -1)[..., None])[..., 0]
        delta = [sol[..., d] for d in range(dims)]
    spread_m = np.sqrt(np.maximum(spread_eig, 0.0) * inv_n)
    well_posed = (spread_m >= options.min_anchor_spread_m) & (spread_eig > 1e-12 * spread_max)
    no_fix = np.where(well_posed, NoFix.FIX, NoFix.COLLINEAR)
    if options.degenerate == "min_norm":
        # Paper-literal eq. (8) through the pseudo-inverse: the offset from the reference lies
        # along the anchors' principal axis v, delta = v (v . w / 2) / lambda_max.
        rank_one = ~well_posed & (eig_max > 1e-9)
        if dims == 2:
            v = _principal_axis_2d(a, b, c, eig_max)
        else:
            v = [vec[..., d, -1] for d in range(dims)]
        along = sum(vd * hw for vd, hw in zip(v, half_w, strict=True)) / np.where(
            rank_one, eig_max, 1.0)
        delta = [np.where(rank_one, vd * along, dd) for vd, dd in zip(v, delta, strict=True)]
        no_fix = np.where(rank_one, NoFix.FIX, no_fix)
    no_fix = np.where(n < 3, NoFix.TOO_FEW_ANCHORS, no_fix).astype(np.int64)
    delta = [np.where(no_fix == NoFix.FIX, dd, np.nan) for dd in delta]
    return delta, no_fix, spread_m


def _eig_sym2(a: FloatArray, b: FloatArray, c: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Eigenvalues (min, max) of the symmetric 2x2 matrices [[a, b], [b, c]]."""
    mean, radius = 0.5 * (a + c), np.hypot(0.5 * (a - c), b)
    return mean - radius, mean + radius


def _principal_axis_2d(a: FloatArray, b: FloatArray, c: FloatArray,
                       eig_max: FloatArray) -> Columns:
    """Unit eigenvector of the larger eigenvalue ``eig_max`` of [[a, b], [b, c]]."""
    vx = np.where(a >= c, eig_max - c, b)
    vy = np.where(a >= c, b, eig_max - a)
    norm = np.hypot(vx, vy)
    ok = norm > 0
    safe = np.where(ok, norm, 1.0)
    return [np.where(ok, vx / safe, 1.0), np.where(ok, vy / safe, 0.0)]


def _stack_rows(rows: list[Columns]) -> FloatArray:
    """A (..., D, D) array from D rows of D broadcastable arrays."""
    flat = np.broadcast_arrays(*[x for row in rows for x in row])
    dims = len(rows)
    return np.stack(flat, axis=-1).reshape(*flat[0].shape, dims, dims)


def pick(index: IntArray, choices: FloatArray) -> FloatArray:
    """``choices[index[...]]`` along the first axis of ``choices`` (S, ...), for small S."""
    out = np.broadcast_to(choices[0], np.broadcast_shapes(index.shape, choices.shape[1:]))
    for k in range(1, choices.shape[0]):
        out = np.where(index == k, choices[k], out)
    return out


def _sym(m: list[Columns], d: int, e: int) -> FloatArray:
    """Entry (d, e) of a symmetric matrix stored as its upper triangle."""
    return m[d][e] if d <= e else m[e][d]


def _well_conditioned_3d(system: _LinearSystem) -> npt.NDArray[np.bool_]:
    """Whether the anchors' 3D scatter spreads at least 1/MAX_SPREAD_RATIO_3D as much in its
    thinnest direction as in its widest: a single low anchor (say, one taken during the climb)
    makes z observable on paper but amplifies range noise into metres of error, and then the
    horizontal solve with the known target altitude is the better estimate."""
    n = np.maximum(system.n, 1.0)
    centred = [[_sym(system.m, d, e) - system.offset_sum[d] * system.offset_sum[e] / n
                for e in range(3)] for d in range(3)]
    eig = np.linalg.eigvalsh(_stack_rows(centred))
    return np.asarray(eig[..., 0] * MAX_SPREAD_RATIO_3D**2 >= eig[..., -1])


def _strict(options: SolverOptions) -> SolverOptions:
    """The same options without the min-norm fallback (used for the 3D system)."""
    return SolverOptions(min_anchor_spread_m=options.min_anchor_spread_m)


def _batch_fix(position: Columns, no_fix: IntArray, spread: FloatArray) -> BatchFix:
    """Pack per-coordinate estimates into a :class:`BatchFix` (NaN where there is no fix)."""
    ok = no_fix == NoFix.FIX
    pos = np.stack([np.where(ok, np.asarray(p, dtype=float), np.nan) for p in
                    np.broadcast_arrays(*position)], axis=-1)
    return BatchFix(pos, no_fix.astype(np.int64), np.asarray(spread, dtype=float))
