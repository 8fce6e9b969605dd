"""The per-scan kernels: one compiled call per scan from ranges to line rows, no Python per line.

:func:`hybrid_scan` runs the hybrid's steps (see :mod:`segmenter.methods`), :func:`split_scan`
the split and split-merge baselines; both end in :func:`line_rows`. The steps are plain loops
over arrays in their own modules, compiled by numba (``nogil``: the daemon's other threads run
meanwhile; ``cache``: compiled once per install). Under ``NUMBA_DISABLE_JIT=1`` the same source
runs as Python, the reference the compiled code is tested against.

The scan's parameters come as one float64 array (:func:`param_array`, indices ``P_*``).
"""

from __future__ import annotations

import math

import numpy as np

from scanseg.jit import kernel

from .consolidate import N_TOLERANCES, T_EPS, Tolerances, consolidate_lines
from .corners import settle_corners
from .draws import scan_hash, scan_state
from .explained import explained
from .extend import extend_lines
from .fit import LineArrays, PointArrays, add_point, fit_cov, fit_lines, hypot
from .merge import merge_adjacent
from .params import Params
from .points import Geometry, scan_points, trim_run_ends
from .ransac import ransac_groups
from .split import split
from .steps import split_steps

# indices into the parameter array
P_RANGE_MIN = 0
P_RANGE_MAX = 1
P_LAM = 2  # rad
P_GAP_SIGMA = 3
P_ISOLATED = 4
P_TRIM = 5
P_D_MAX = 6
P_D_MAX_PER_M = 7
P_EPS = 8
P_EPS_PER_M = 9
P_N_MIN = 10  # scaled to the scan's step
P_TRIALS = 11
P_ROUNDS = 12
P_CORNER_REACH = 13
P_EXTEND = 14
P_MERGE_CHI2 = 15
P_MERGE_RMS = 16
P_MERGE_GAP_BEAMS = 17  # scaled to the scan's step
P_MERGE_GAP = 18
P_SIGMA_MIN = 19
P_MIN_LENGTH = 20
P_MAX_RMS = 21
P_NOISE_EPS = 22
P_NOISE_D_MAX = 23
P_EXTEND_SKIP = 24
P_CONSOLIDATE = 25
P_MIN_DENSITY = 26
P_CURVE_LENGTH = 27
P_CURVE_T = 28
P_TRIM_REACH = 29  # scaled to the scan's step
P_STEP_ALPHA = 30
P_SIN_GRAZING = 31
P_EXPLAINED = 32
P_TOL = 33  # the consolidation's Tolerances.array() (its eps the scan's own at run time)
N_PARAMS = P_TOL + N_TOLERANCES

#: Columns of a line's float row: start (x, y), end (x, y) m, rho m, alpha rad, rms m ...
ROW_FIELDS = ("sx", "sy", "ex", "ey", "rho", "alpha", "rms")
#: ... and of its int row: inliers, first and last beam.
INT_FIELDS = ("n", "first_beam", "last_beam")


#: The parameter-array slots that hold a :class:`~segmenter.params.Params` field as it is.
_AS_IS: tuple[tuple[int, str], ...] = (
    (P_RANGE_MIN, "range_min"),
    (P_RANGE_MAX, "range_max"),
    (P_GAP_SIGMA, "gap_sigma"),
    (P_ISOLATED, "isolated_max"),
    (P_TRIM, "trim_ends"),
    (P_D_MAX, "d_max"),
    (P_D_MAX_PER_M, "d_max_per_m"),
    (P_EPS, "eps"),
    (P_EPS_PER_M, "eps_per_m"),
    (P_ROUNDS, "max_rounds"),
    (P_CORNER_REACH, "corner_reach"),
    (P_EXTEND, "extend"),
    (P_MERGE_CHI2, "merge_chi2"),
    (P_MERGE_RMS, "merge_rms"),
    (P_MERGE_GAP, "merge_gap"),
    (P_SIGMA_MIN, "sigma_min"),
    (P_MIN_LENGTH, "min_length"),
    (P_MAX_RMS, "max_rms"),
    (P_NOISE_EPS, "noise_eps"),
    (P_NOISE_D_MAX, "noise_d_max"),
    (P_EXTEND_SKIP, "extend_skip"),
    (P_CONSOLIDATE, "consolidate"),
    (P_MIN_DENSITY, "min_density"),
    (P_CURVE_LENGTH, "curve_max_length"),
    (P_CURVE_T, "curve_t"),
    (P_STEP_ALPHA, "step_alpha"),
    (P_EXPLAINED, "explained_share"),
)


def param_array(
    p: Params, n_min: int, merge_gap_beams: int, trials: int, trim_reach: int
) -> np.ndarray:
    """The kernel's ``(N_PARAMS,)`` parameter array of ``p``, with the counts (``n_min``,
    ``merge_gap_beams``, ``trim_reach``) already scaled to the scan's step and the RANSAC trials
    per round."""
    a = np.empty(N_PARAMS)
    for i, name in _AS_IS:
        a[i] = getattr(p, name)
    a[P_LAM] = math.radians(p.gap_lambda_deg)
    a[P_N_MIN] = n_min
    a[P_TRIALS] = trials
    a[P_MERGE_GAP_BEAMS] = merge_gap_beams
    a[P_TRIM_REACH] = trim_reach
    a[P_SIN_GRAZING] = math.sin(math.radians(p.min_grazing_deg))
    a[P_TOL:] = Tolerances.of(p).array()
    a.flags.writeable = False
    return a


@kernel
def _no_lines() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    ints = np.empty((0, len(INT_FIELDS)), dtype=np.int64)
    return np.empty((0, len(ROW_FIELDS))), ints, np.empty((0, 2, 2))


@kernel
def lines_of_inliers(
    x: np.ndarray,
    y: np.ndarray,
    r: np.ndarray,
    theta: np.ndarray,
    inliers: np.ndarray,
    line_of: np.ndarray,
    eps: np.ndarray,
    reach: float,
    settle: bool,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Moments ``(L, 6)`` and first / last inlier point ``(L,)`` of lines given by inliers.

    ``inliers`` ``(T,)`` point indices and ``line_of`` ``(T,)`` their line numbers ``0..L-1``
    (any order). Lines come out in beam order (by first inlier), each line's moments summed in
    the order of ``inliers``. With ``settle``, corners are settled first
    (:func:`~segmenter.corners.settle_corners`, ``eps`` ``(P,)`` m and ``reach`` m) and a point
    that is an inlier of two lines (a split vertex) stays only in the nearer one (the first
    copy on a tie); lines left empty are dropped.
    """
    n = x.shape[0]
    t = inliers.shape[0]
    if t == 0:
        e = np.empty(0, dtype=np.intp)
        return np.empty((0, 6)), e, e
    n_lines = line_of.max() + 1
    first = np.full(n_lines, n, dtype=np.intp)
    for k in range(t):
        first[line_of[k]] = min(first[line_of[k]], inliers[k])
    # lines renumbered in beam order (by first inlier, stable)
    order = np.argsort(first, kind="mergesort")
    rank = np.empty(n_lines, dtype=np.intp)
    for i in range(n_lines):
        rank[order[i]] = i
    line = np.empty(t, dtype=np.intp)
    for k in range(t):
        line[k] = rank[line_of[k]]
    idx = inliers
    keep = np.ones(t, dtype=np.bool_)
    if settle:
        m, first, last = _sum_lines(x, y, idx, line, keep, n_lines)
        fit = fit_lines(m)
        idx, line = settle_corners(x, y, r, theta, idx, line, fit, first, last, eps, reach)
        # a point in two lines (a split vertex): keep it in the nearer one
        t = idx.shape[0]
        keep = np.zeros(t, dtype=np.bool_)
        best = np.full(n, np.inf)
        best_k = np.full(n, -1, dtype=np.intp)
        for k in range(t):
            p = idx[k]
            j = line[k]
            d = abs(x[p] * fit[j, 0] + y[p] * fit[j, 1] - fit[j, 2])
            if best_k[p] < 0 or d < best[p] or (best[p] != best[p] and d == d):
                best[p] = d
                best_k[p] = k
        for k in range(t):
            keep[k] = best_k[idx[k]] == k
    m, first, last = _sum_lines(x, y, idx, line, keep, n_lines)
    alive = m[:, 0] > 0.0
    if alive.all():
        return m, first, last
    return m[alive], first[alive], last[alive]


@kernel
def _sum_lines(
    x: np.ndarray, y: np.ndarray, idx: np.ndarray, line: np.ndarray, keep: np.ndarray, n_lines: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Moments ``(L, 6)`` and first / last point ``(L,)`` of the kept points ``idx`` of lines
    ``line`` (summed in order; an empty line has zero moments)."""
    m = np.zeros((n_lines, 6))
    first = np.full(n_lines, x.shape[0], dtype=np.intp)
    last = np.full(n_lines, -1, dtype=np.intp)
    for k in range(idx.shape[0]):
        if keep[k]:
            p = idx[k]
            j = line[k]
            px = x[p]
            py = y[p]
            m[j, 0] += 1.0
            m[j, 1] += px
            m[j, 2] += py
            m[j, 3] += px * px
            m[j, 4] += px * py
            m[j, 5] += py * py
            first[j] = min(first[j], p)
            last[j] = max(last[j], p)
    return m, first, last


@kernel
def curved(
    x: np.ndarray,
    y: np.ndarray,
    f: int,
    last: int,
    c: float,
    s: float,
    rho: float,
    t_max: float,
    sigma_min: float,
) -> bool:
    """Whether the valid points ``f .. last`` of ``x``, ``y`` bow away from the line ``x c + y s
    = rho``: the residuals regressed on the squared position along the line (-1 at one end, 1
    at the other) give a bow whose t statistic exceeds ``t_max`` and which is over twice the
    residual sigma (``sigma_min`` m at least); a straight wall has none."""
    n = last + 1 - f
    if n < 6:
        return False
    lo = math.inf
    hi = -math.inf
    for k in range(f, last + 1):
        along = y[k] * c - x[k] * s
        lo = min(lo, along)
        hi = max(hi, along)
    if not hi > lo:
        return False
    mid = 0.5 * (lo + hi)
    # (centred) squared position q; its scale cancels in the t statistic (rho too)
    q = np.empty(n)
    mean = 0.0
    for k in range(n):
        a = y[f + k] * c - x[f + k] * s - mid
        q[k] = a * a
        mean += q[k]
    mean /= n
    sqq = 0.0
    sqe = 0.0
    se = 0.0
    see = 0.0
    for k in range(n):
        q[k] -= mean
        e = x[f + k] * c + y[f + k] * s
        sqq += q[k] * q[k]
        sqe += q[k] * e
        se += e
        see += e * e
    if not sqq > 0.0:
        return False
    bow = sqe / sqq  # the regression slope of the residuals on q
    ss = see - se * se / n - bow * bow * sqq  # residual sum of squares of that fit
    sigma = math.sqrt(max(ss, 0.0) / (n - 2))
    if sigma_min > sigma:
        sigma = sigma_min
    # the bow between the middle and the ends, in m: q spans (half the extent)^2
    sag = abs(bow) * 0.25 * (hi - lo) ** 2
    return sag > 2.0 * sigma and abs(bow) * math.sqrt(sqq) > t_max * sigma


@kernel
def range_noise(r: np.ndarray, run_start: np.ndarray) -> float:
    """Robust estimate (m) of the scan's range noise sigma from the second differences of the
    ranges ``r`` ``(P,)`` of consecutive points in one run (runs start at ``run_start``; MAD;
    ``sqrt(6)``: a second difference sums three noisy ranges with weights 1, -2, 1). NaN with
    fewer than 8 such triples."""
    n = r.shape[0]
    if n < 3:
        return math.nan
    inside = np.ones(n, dtype=np.bool_)
    for k in run_start:
        inside[k] = False  # a triple must not straddle a run's start
    d2 = np.empty(n - 2)
    k = 0
    for i in range(n - 2):
        if inside[i + 1] and inside[i + 2]:
            d2[k] = abs(r[i] - 2.0 * r[i + 1] + r[i + 2])
            k += 1
    if k < 8:
        return math.nan
    return np.median(d2[:k]) * 1.4826 / math.sqrt(6.0)


@kernel
def line_rows(
    lines: LineArrays,
    pts: PointArrays,
    prm: np.ndarray,
    eps: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The output lines ``(m, first, last)``: moments ``(L, 6)`` with first / last inlier
    ``(L,)`` (indices into the valid points ``pts``, ``(x, y, r, theta, beam)`` each ``(A,)``).

    Returns the rows ``(K, len(ROW_FIELDS))`` float, ``(K, len(INT_FIELDS))`` int and the
    ``(K, 2, 2)`` covariances of ``(rho,
    alpha)``. Dropped: lines of fewer than ``n_min`` inliers or no finite fit; lines whose
    inliers are sparse among the valid beams they span (fewer than ``min_density`` of them: a
    line drawn through scattered points, spurious returns, clutter); worse than ``max_rms``
    (when > 0); radial smears (a line crossing beams that span ``dth`` at range >= ``r`` is at
    least ~ ``r * dth`` long; a shorter one is a radial smear of noisy points, near-field
    clutter, not a surface); lines that every beam meets at less than ``min_grazing_deg``
    (a fit along the beams through an object's points and the mixed pixels behind it: a
    surface seen that obliquely does not keep its points in one run, see ``gap_lambda_deg``);
    shorter than ``min_length``; and arcs shorter than ``curve_max_length`` (:func:`curved`: a
    round pillar, a bin, not a flat surface). Of the lines left, those the others explain
    (:func:`~segmenter.explained.explained`, points within ``eps + eps_per_m * r`` m; ``eps``
    0: no such test) are dropped last.
    """
    m, first, last = lines
    x, y, r, theta, beam = pts
    n_lines = m.shape[0]
    rows = np.empty((n_lines, len(ROW_FIELDS)))
    ints = np.empty((n_lines, len(INT_FIELDS)), dtype=np.int64)
    cov = np.empty((n_lines, 2, 2))
    n_min = prm[P_N_MIN]
    max_rms = prm[P_MAX_RMS]
    min_length = prm[P_MIN_LENGTH]
    ends = np.empty((n_lines, 2), dtype=np.intp)  # each row's first / last point
    k = 0
    for i in range(n_lines):
        c, s, rho, rms, c00, c01, c11 = fit_cov(m[i], prm[P_SIGMA_MIN])
        n = m[i, 0]
        if not (math.isfinite(rho) and n >= n_min):
            continue
        f = first[i]
        e = last[i]
        if n < prm[P_MIN_DENSITY] * (e - f + 1):
            continue
        if max_rms > 0.0 and not rms <= max_rms:
            continue
        df = x[f] * c + y[f] * s - rho
        de = x[e] * c + y[e] * s - rho
        sx = x[f] - df * c
        sy = y[f] - df * s
        ex = x[e] - de * c
        ey = y[e] - de * s
        length = hypot(ex - sx, ey - sy)
        if not length >= 0.5 * min(r[f], r[e]) * abs(theta[e] - theta[f]):
            continue
        # a beam meets the line at asin(rho / range): most steeply at the nearer end, unless
        # the foot of the normal (along-line position 0) lies between the ends
        if (sy * c - sx * s) * (ey * c - ex * s) > 0.0 and rho < prm[P_SIN_GRAZING] * min(
            hypot(sx, sy), hypot(ex, ey)
        ):
            continue
        if min_length > 0.0 and not length >= min_length:
            continue
        if length < prm[P_CURVE_LENGTH] and curved(
            x, y, f, e, c, s, rho, prm[P_CURVE_T], prm[P_SIGMA_MIN]
        ):
            continue
        alpha = math.atan2(s, c)
        if alpha <= -math.pi:
            alpha += 2.0 * math.pi
        row = rows[k]
        row[0] = sx
        row[1] = sy
        row[2] = ex
        row[3] = ey
        row[4] = rho
        row[5] = alpha
        row[6] = rms
        ints[k, 0] = int(n)
        ints[k, 1] = beam[f]
        ints[k, 2] = beam[e]
        cov[k, 0, 0] = c00
        cov[k, 0, 1] = c01
        cov[k, 1, 0] = c01
        cov[k, 1, 1] = c11
        ends[k, 0] = f
        ends[k, 1] = e
        k += 1
    if eps > 0.0 and prm[P_EXPLAINED] > 0.0 and k > 1:
        stay = ~explained(
            rows[:k], ints[:k, 0], ends[:k], x, y, r, eps, prm[P_EPS_PER_M], prm[P_EXPLAINED], n_min
        )
        if not stay.all():
            return rows[:k][stay], ints[:k][stay], cov[:k][stay]
    return rows[:k], ints[:k], cov[:k]


@kernel
def _points(
    ranges: np.ndarray, geo: Geometry, prm: np.ndarray, isolated: int
) -> tuple[
    np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray
]:
    """:func:`~segmenter.points.scan_points` of ``ranges`` ``(N,)`` m on ``geo`` with the
    range limits (m) and breakpoint rule of ``prm``, runs of at most ``isolated`` points
    dropped (0: none)."""
    return scan_points(
        ranges, geo, prm[P_RANGE_MIN], prm[P_RANGE_MAX], prm[P_LAM], prm[P_GAP_SIGMA], isolated
    )


@kernel
def hybrid_scan(
    ranges: np.ndarray, geo: Geometry, prm: np.ndarray, seed: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The hybrid on one scan: ``ranges`` ``(N,)`` m of the beams of the geometry ``geo``
    (:meth:`~segmenter.points.GeometryCache.geometry`), the parameters ``prm`` and the base
    seed of the RANSAC draws (the scan's stream is :func:`~segmenter.draws.scan_state` of it
    and the scan's hash). Returns :func:`line_rows`."""
    n_min = int(prm[P_N_MIN])
    state = scan_state(seed, scan_hash(ranges))
    ab, ax, ay, ar, at, pos, rs, re = _points(ranges, geo, prm, int(prm[P_ISOLATED]))
    if pos.shape[0] == 0:
        return _no_lines()
    x, y, r, th, beam = ax[pos], ay[pos], ar[pos], at[pos], ab[pos]
    # thresholds follow the scan's own range noise (dark or shiny surfaces, other scanners)
    sigma = range_noise(r, rs)
    eps0 = prm[P_EPS]
    if prm[P_NOISE_EPS] * sigma > eps0:
        eps0 = prm[P_NOISE_EPS] * sigma
    d_max0 = prm[P_D_MAX]
    if prm[P_NOISE_D_MAX] * sigma > d_max0:
        d_max0 = prm[P_NOISE_D_MAX] * sigma
    # steps 2-4: run ends trimmed, robust split, RANSAC in each subset
    thr = d_max0 + prm[P_D_MAX_PER_M] * r
    if prm[P_TRIM] != 0.0:
        ts, te = trim_run_ends(x, y, rs, re, thr, int(prm[P_TRIM_REACH]))
    else:
        ts, te = rs, re
    s, e = split(x, y, thr, ts, te, True, n_min)
    if s.shape[0] == 0:
        return _no_lines()
    eps = eps0 + prm[P_EPS_PER_M] * r
    inliers, line_of = ransac_groups(
        x, y, eps, s, e, n_min, int(prm[P_TRIALS]), int(prm[P_ROUNDS]), state
    )
    # steps 5-6: corners settled, split vertices kept once, neighbours merged
    m, first, last = lines_of_inliers(x, y, r, th, inliers, line_of, eps, prm[P_CORNER_REACH], True)
    m, first, last = _merge((m, first, last), (x, y, r, th, beam), rs, prm)
    first = pos[first]
    last = pos[last]
    # step 7: lines grown over the isolated points that continue them
    if prm[P_EXTEND] != 0.0:
        m, first, last, _ = extend_lines(
            ax, ay, ar, m, first, last, fit_lines(m), eps0, prm[P_EPS_PER_M],
            int(prm[P_EXTEND_SKIP]),
        )  # fmt: skip
    # step 8: one wall, one line
    if prm[P_CONSOLIDATE] != 0.0:
        tol = prm[P_TOL:].copy()
        tol[T_EPS] = eps0
        m, first, last, _ = consolidate_lines(
            (m, first, last), (ax, ay, ar, at, ab), (ranges, geo[0], geo[1], geo[2]), tol
        )
    # step 9: a line across a step (two parallel surfaces) is two
    if prm[P_STEP_ALPHA] > 0.0:
        m, first, last, _ = split_steps(
            (m, first, last), ax, ay, ar, eps0, prm[P_EPS_PER_M], sigma, prm[P_TOL:],
            prm[P_STEP_ALPHA], prm[P_N_MIN], prm[P_MIN_LENGTH],
        )  # fmt: skip
    return line_rows((m, first, last), (ax, ay, ar, at, ab), prm, eps0)


@kernel
def _merge(
    lines: LineArrays,
    pts: PointArrays,
    run_start: np.ndarray,
    prm: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`~segmenter.merge.merge_adjacent` with the merge thresholds of ``prm``."""
    return merge_adjacent(
        lines, pts, run_start, prm[P_MERGE_CHI2], int(prm[P_MERGE_GAP_BEAMS]), prm[P_MERGE_GAP],
        prm[P_LAM], prm[P_SIGMA_MIN], prm[P_MERGE_RMS],
    )  # fmt: skip


@kernel
def split_scan(
    ranges: np.ndarray, geo: Geometry, prm: np.ndarray, merge: bool
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The split baseline (``merge``: split-merge, lone outliers dropped first and neighbouring
    collinear lines merged) on one scan, arguments as :func:`hybrid_scan`: every split subset is
    fitted as one line."""
    n_min = int(prm[P_N_MIN])
    ab, ax, ay, ar, at, pos, rs, re = _points(
        ranges, geo, prm, int(prm[P_ISOLATED]) if merge else 0
    )
    if pos.shape[0] == 0:
        return _no_lines()
    x, y, r, th, beam = ax[pos], ay[pos], ar[pos], at[pos], ab[pos]
    s, e = split(x, y, np.full(x.shape[0], prm[P_D_MAX]), rs, re, False, n_min)
    if s.shape[0] == 0:
        return _no_lines()
    m = np.zeros((s.shape[0], 6))
    for j in range(s.shape[0]):
        for p in range(s[j], e[j]):
            add_point(m[j], x[p], y[p], 1.0)
    first = s
    last = e - 1
    if merge:
        m, first, last = _merge((m, first, last), (x, y, r, th, beam), rs, prm)
    return line_rows((m, pos[first], pos[last]), (ax, ay, ar, at, ab), prm, 0.0)
