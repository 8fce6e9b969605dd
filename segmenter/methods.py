"""The segmenters: the hybrid (robust split + RANSAC + merge) and the three baselines.

All share one API: ``segmenter(ranges, angles) -> list[Line]`` with ``ranges`` ``(N,)`` m (NaN =
no echo) and ``angles`` ``(N,)`` rad in the sensor frame.

The hybrid, step by step (every step vectorised over the whole scan; parameters in
:class:`~segmenter.params.Params`):

1. valid beams to points; runs of consecutive valid beams, cut where the gap exceeds the
   adaptive breakpoint distance (grows with range and beam spacing, ``gap_lambda_deg``);
   lone points between two runs (spurious returns, mixed pixels at depth edges) are dropped and
   the runs rejoined; runs of two or more points stay (real occluders: posts, chair legs);
2. a point at a run's end that is off the run's line is trimmed;
3. recursive split at the point farthest from the chord, robust: only where at least two
   adjacent points on the same side exceed ``d_max + d_max_per_m * r``;
4. RANSAC inside each split subset (``m = log(1 - s) / log(1 - (1 - e)^2)`` pairs, all subsets
   scored as one array), lines of at least ``n_min`` inliers within ``eps + eps_per_m * r``,
   refitted by total least squares, removed, repeated;
5. corners settled (points go to the line on their side of the intersection), a split vertex
   kept only in the nearer line;
6. merge of beam-order neighbours across small gaps (chi-square on ``(rho, alpha)``), never
   across an occluder;
7. lines grown over isolated points that continue them (far ends of grazing walls);
8. total least squares fit, endpoints the projections of the extreme inliers.
"""

from __future__ import annotations

import math
import zlib
from typing import Protocol

import numpy as np

from .consolidate import Tolerances, consolidate
from .corners import settle_corners
from .errors import SegmenterError
from .extend import extend_lines
from .fit import Fit, label_moments, moments
from .line import Line, make_line
from .merge import merge_adjacent
from .params import Params, ransac_trials, scaled_count
from .points import GeometryCache, Points, breaks, check_input, prepare, trim_run_ends
from .ransac import ransac_groups, sequential_ransac
from .split import concat_ranges, split

METHODS: tuple[str, ...] = ("hybrid", "split", "split-merge", "ransac")


class Segmenter(Protocol):
    """``(ranges (N,) m, angles (N,) rad) -> list[Line]``."""

    def __call__(self, ranges: np.ndarray, angles: np.ndarray) -> list[Line]: ...


def scan_seed(ranges: np.ndarray) -> int:
    """A 32-bit seed from a scan's own beams: ``ranges`` ``(N,)`` m quantised to mm (no echo and
    out-of-range values to fixed codes), so that float32 or float64 copies of one scan agree."""
    r = np.asarray(ranges, dtype=np.float64)
    mm = np.rint(np.nan_to_num(r, nan=-1.0, posinf=-2.0, neginf=-3.0) * 1000.0)
    return zlib.crc32(np.clip(mm, -(2**31), 2**31 - 1).astype(np.int32).tobytes())


class _Base:
    """Shared state: parameters, base seed, per-geometry trig cache.

    Every call draws its RANSAC samples from a generator seeded by ``(seed, scan_seed(ranges))``:
    a scan's lines depend on that scan and the base seed only, not on the scans before it, the
    thread or the process."""

    method = ""

    def __init__(self, params: Params, seed: int) -> None:
        self.params = params
        self.seed = seed
        self._cache = GeometryCache()
        self._lam = math.radians(params.gap_lambda_deg)
        self._scaled: dict[float, tuple[int, int]] = {}

    def __repr__(self) -> str:
        return f"make_segmenter({self.method!r}, seed={self.seed}, params={self.params!r})"

    def __call__(self, ranges: np.ndarray, angles: np.ndarray) -> list[Line]:
        """Lines of one scan: ``ranges`` ``(N,)`` m (NaN = no echo), ``angles`` ``(N,)`` rad,
        ascending or descending (a scanner mounted upside down); beam indices refer to the
        arrays as given."""
        ranges, angles = check_input(ranges, angles)
        n = angles.shape[0]
        if n < 2 or not angles[0] > angles[n - 1]:
            return self._segment(ranges, angles)
        lines = self._segment(ranges[::-1], angles[::-1])
        last = n - 1
        out = []
        for ln in reversed(lines):
            beams = (last - ln.last_beam, last - ln.first_beam)
            fields = (ln.rho, ln.alpha, ln.covariance, ln.n_inliers, ln.rms, *beams)
            out.append(make_line(ln.end, ln.start, *fields))
        return out

    def _segment(self, ranges: np.ndarray, angles: np.ndarray) -> list[Line]:
        raise NotImplementedError

    def _rng(self, ranges: np.ndarray) -> np.random.Generator:
        """The generator of this scan's RANSAC draws."""
        return np.random.default_rng((self.seed, scan_seed(ranges)))

    # --- steps ---------------------------------------------------------------------------
    def _points(self, ranges: np.ndarray, angles: np.ndarray, isolated: int) -> Points:
        p = self.params
        return prepare(
            ranges,
            angles,
            self._cache,
            range_min=p.range_min,
            range_max=p.range_max,
            gap_lambda_deg=p.gap_lambda_deg,
            gap_sigma=p.gap_sigma,
            isolated_max=isolated,
        )

    def _counts(self, step: float) -> tuple[int, int]:
        """``(n_min, merge_gap_beams)`` scaled to the beam step ``step`` (rad), cached."""
        got = self._scaled.get(step)
        if got is None:
            p = self.params
            got = (
                scaled_count(p.n_min, step, p.n_min_floor),
                scaled_count(p.merge_gap_beams, step, 1),
            )
            self._scaled[step] = got
        return got

    def _n_min(self, pts: Points) -> int:
        return self._counts(pts.step)[0]

    def _merge(
        self, pts: Points, m: np.ndarray, first: np.ndarray, last: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        p = self.params
        return merge_adjacent(
            m,
            first,
            last,
            pts,
            chi2=p.merge_chi2,
            gap_beams=self._counts(pts.step)[1],
            gap=p.merge_gap,
            lam=self._lam,
            sigma_min=p.sigma_min,
            rms=p.merge_rms,
        )

    def _lines(
        self,
        pts: Points,
        m: np.ndarray,
        first: np.ndarray,
        last: np.ndarray,
        fit: Fit | None = None,
        grown: bool = False,
    ) -> list[Line]:
        """Line objects from moments ``(6, L)`` and first/last inlier point indices ``(L,)``.

        ``first`` / ``last`` index the points of ``pts`` or, with ``grown``, all its valid points
        (``pts.all_*``).
        """
        if m.shape[1] == 0:
            return []
        if fit is None:
            fit = Fit(m)
        if not grown:
            first, last = pts.pos[first], pts.pos[last]
        cov = fit.covariance(self.params.sigma_min)
        # the few lines one by one in Python floats (numpy calls cost more than the arithmetic);
        # the end points' data read point by point, only for the lines that need it
        fl, ll = first.tolist(), last.tolist()
        ax, ay, ar, ath, ab = (
            pts.all_x.item,
            pts.all_y.item,
            pts.all_r.item,
            pts.all_theta.item,
            pts.all_beam.item,
        )
        n_min = self._n_min(pts)
        max_rms = self.params.max_rms
        min_length = self.params.min_length
        min_density = self.params.min_density
        curve_length, curve_t = self.params.curve_max_length, self.params.curve_t
        sigma_min = self.params.sigma_min
        pi, two_pi, isfinite, hypot = math.pi, 2.0 * math.pi, math.isfinite, math.hypot
        out: list[Line] = []
        rows = zip(
            fit.cos.tolist(),
            fit.sin.tolist(),
            fit.rho.tolist(),
            fit.alpha.tolist(),
            fit.rms.tolist(),
            m[0].tolist(),
            strict=True,
        )
        for i, (c, s, rho, alpha, rms, n) in enumerate(rows):
            if not (isfinite(rho) and n >= n_min):
                continue
            f, l_ = fl[i], ll[i]
            # inliers sparse among the valid beams they span: a line drawn through scattered
            # points (spurious returns, clutter), not a surface
            if n < min_density * (l_ - f + 1):
                continue
            if max_rms > 0.0 and not rms <= max_rms:
                continue
            xf, yf, xl, yl = ax(f), ay(f), ax(l_), ay(l_)
            df = xf * c + yf * s - rho
            dl = xl * c + yl * s - rho
            sx, sy = xf - df * c, yf - df * s
            ex, ey = xl - dl * c, yl - dl * s
            # a line crossing beams that span dth at range >= r is at least ~ r * dth long; a
            # shorter one is a radial smear of noisy points (near-field clutter), not a surface
            length = hypot(ex - sx, ey - sy)
            span = abs(ath(l_) - ath(f))
            if not length >= 0.5 * min(ar(f), ar(l_)) * span:
                continue
            if min_length > 0.0 and not length >= min_length:
                continue
            if length < curve_length and _curved(pts, f, l_, c, s, rho, curve_t, sigma_min):
                continue  # an arc (a round pillar, a bin), not a flat surface
            if alpha <= -pi:
                alpha += two_pi
            out.append(
                make_line((sx, sy), (ex, ey), rho, alpha, cov[i], int(n), rms, ab(f), ab(l_))
            )
        return out

    def _from_inliers(
        self,
        pts: Points,
        inliers: np.ndarray,
        line_of: np.ndarray,
        eps: np.ndarray | None = None,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Moments ``(6, L)`` and first / last inlier point of lines given by their inliers.

        ``inliers`` ``(T,)`` point indices and ``line_of`` ``(T,)`` their line numbers (any
        order). Lines come out in beam order. With ``eps`` ``(P,)``, corners are settled first
        (:func:`~segmenter.corners.settle_corners`) and a point that is an inlier of two lines (a
        split vertex) stays only in the nearer one.
        """
        if inliers.shape[0] == 0:
            e = np.empty(0, dtype=np.intp)
            return np.empty((6, 0)), e, e
        x, y = pts.x, pts.y
        # the usual case (one RANSAC round): inliers ascending and lines numbered 0, 1, ... in
        # beam order, so each line's inliers are one block, its first / last inlier the ends
        ordered = not np.count_nonzero(inliers[1:] < inliers[:-1])
        b = _blocks(line_of) if ordered else None
        n_lines = int(line_of[-1]) + 1
        if b is not None and b.shape[0] == n_lines + 1 and not line_of[0]:
            m = label_moments(x, y, inliers, line_of, n_lines, ends=False)[0]
            first, last = inliers[b[:-1]], inliers[b[1:] - 1]
        else:
            n_lines = int(line_of.max()) + 1
            # lines renumbered in beam order (by first inlier) before their moments are summed:
            # per line the same points in the same order, so the same sums
            first = np.empty(n_lines, dtype=np.intp)
            first.fill(x.shape[0])
            np.minimum.at(first, line_of, inliers)
            order = first.argsort(kind="stable")
            rank = np.empty_like(order)
            rank[order] = np.arange(n_lines)
            line_of = rank[line_of]
            m, first, last = label_moments(x, y, inliers, line_of, n_lines)
        if eps is None:
            return m, first, last
        fit = Fit(m)
        idx, line_of = settle_corners(
            pts,
            inliers,
            line_of,
            fit,
            first,
            last,
            eps,
            reach=self.params.corner_reach,
        )
        # a point in two lines (a split vertex): keep it in the nearer one
        keep = _nearer_copy(idx, line_of, fit, x, y, ordered)
        if keep is not None:
            idx, line_of = idx[keep], line_of[keep]
        # still in blocks when the corners moved points only to the neighbour's side
        b = _blocks(line_of) if ordered else None
        if b is None:
            m, first, last = label_moments(x, y, idx, line_of, n_lines)
            alive = m[0] > 0
            if np.count_nonzero(alive) != alive.shape[0]:
                m, first, last = m[:, alive], first[alive], last[alive]
            return m, first, last
        m = label_moments(x, y, idx, line_of, n_lines, ends=False)[0]
        alive = m[0] > 0
        if np.count_nonzero(alive) != alive.shape[0]:
            m = m[:, alive]  # the blocks are the lines left, in order
        return m, idx[b[:-1]], idx[b[1:] - 1]

    def _split(
        self, pts: Points, thr: np.ndarray, rs: np.ndarray, re: np.ndarray, robust: bool
    ) -> tuple[np.ndarray, np.ndarray]:
        """Split the runs ``[rs, re)`` with split distances ``thr`` ``(P,)`` m."""
        long = (re - rs) >= self._n_min(pts)
        return split(pts.x, pts.y, thr, rs[long], re[long], robust=robust)


def _curved(
    pts: Points, f: int, last: int, c: float, s: float, rho: float, t_max: float, sigma_min: float
) -> bool:
    """Whether the valid points ``f .. last`` (indices into ``pts.all_*``) bow away from the line
    ``x c + y s = rho``: the residuals regressed on the squared position along the line (-1 at
    one end, 1 at the other) give a bow whose t statistic exceeds ``t_max`` and which is over
    twice the residual sigma (``sigma_min`` m at least); a straight wall has none."""
    x = pts.all_x[f : last + 1]
    y = pts.all_y[f : last + 1]
    n = x.shape[0]
    if n < 6:
        return False
    e = x * c + y * s
    along = y * c - x * s
    lo, hi = float(along.min()), float(along.max())
    if not hi > lo:
        return False
    q = along - 0.5 * (lo + hi)
    q *= q
    q -= q.mean()  # (centred) squared position; its scale cancels in the t statistic
    sqq = float(q @ q)
    if not sqq > 0.0:
        return False
    bow = float(q @ e) / sqq  # the regression slope of the residuals on q (rho cancels too)
    se = float(e.sum())
    ss = float(e @ e) - se * se / n - bow * bow * sqq  # residual sum of squares of that fit
    sigma = max(math.sqrt(max(ss, 0.0) / (n - 2)), sigma_min)
    # the bow between the middle and the ends, in m: q spans (half the extent)^2
    sag = abs(bow) * 0.25 * (hi - lo) ** 2
    return sag > 2.0 * sigma and abs(bow) * math.sqrt(sqq) > t_max * sigma


def range_noise(pts: Points) -> float:
    """Robust estimate (m) of the scan's range noise sigma from the second differences of the
    ranges of consecutive points in one run (MAD; ``sqrt(6)``: a second difference sums three
    noisy ranges with weights 1, -2, 1). NaN with fewer than 8 such triples."""
    r = pts.r
    if r.shape[0] < 3:
        return math.nan
    d2 = np.abs(r[:-2] - 2.0 * r[1:-1] + r[2:])
    inside = np.ones(r.shape[0], dtype=bool)
    inside[pts.run_start] = False  # a triple must not straddle a run's start
    ok = inside[1:-1] & inside[2:]
    if np.count_nonzero(ok) < 8:
        return math.nan
    return float(np.median(d2[ok])) * 1.4826 / math.sqrt(6.0)


def _blocks(label: np.ndarray) -> np.ndarray | None:
    """Bounds ``(B + 1,)`` of the ``B`` blocks of equal values of ``label`` ``(T,)``: block ``k``
    is ``[b[k], b[k + 1])``; None when ``label`` is empty or decreases somewhere."""
    if label.shape[0] == 0:
        return None
    d = label[1:] - label[:-1]
    if np.count_nonzero(d < 0):
        return None
    cut = d.nonzero()[0]
    b = np.empty(cut.shape[0] + 2, dtype=np.intp)
    b[0] = 0
    np.add(cut, 1, out=b[1:-1])
    b[-1] = label.shape[0]
    return b


def _nearer_copy(
    idx: np.ndarray, line_of: np.ndarray, fit: Fit, x: np.ndarray, y: np.ndarray, ordered: bool
) -> np.ndarray | None:
    """Keep mask ``(T,)`` that leaves each point of ``idx`` ``(T,)`` only in the line (of
    ``line_of``, fitted by ``fit``) it is nearest to (the first copy on a tie); None when every
    point is in one line. ``ordered``: ``idx`` is ascending, so a point's copies are neighbours.
    """
    if ordered:
        same = (idx[1:] - idx[:-1]) < 1
        n_same = np.count_nonzero(same)
        if not n_same:
            return None
        if n_same == 1 or not np.count_nonzero(same[1:] & same[:-1]):  # only pairs
            k = same.nonzero()[0]
            both = np.concatenate((k, k + 1))
            bi = idx[both]
            dist = fit.distance(line_of[both], x[bi], y[bi])
            keep = np.empty(idx.shape[0], dtype=bool)
            keep.fill(True)
            keep[(k + 1) - (dist[n_same:] < dist[:n_same])] = False
            return keep
    count = np.bincount(idx, minlength=x.shape[0])
    dup = (count[idx] > 1).nonzero()[0]
    if not dup.shape[0]:
        return None
    di = idx[dup]
    dist = fit.distance(line_of[dup], x[di], y[di])
    o = np.lexsort((dist, di))
    worse = np.empty(o.shape[0], dtype=bool)
    worse.fill(True)
    worse[0] = False
    worse[1:] = di[o][1:] == di[o][:-1]
    keep = np.empty(idx.shape[0], dtype=bool)
    keep.fill(True)
    keep[dup[o[worse]]] = False
    return keep


class HybridSegmenter(_Base):
    """The paper's split + RANSAC made robust (see the module docstring for the steps)."""

    method = "hybrid"

    def _ransac(
        self, pts: Points, rng: np.random.Generator, eps0: float, d_max0: float
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """Steps 2-4: run ends trimmed, robust split, RANSAC in each subset. Returns ``(eps (P,)
        m, inliers, line_of)`` as :func:`~segmenter.ransac.ransac_groups` gives them, or None
        when no subset has ``n_min`` points."""
        p = self.params
        n_min = self._n_min(pts)
        thr = d_max0 + p.d_max_per_m * pts.r
        if p.trim_ends:
            rs, re = trim_run_ends(pts, thr)
        else:
            rs, re = pts.run_start, pts.run_end
        s, e = self._split(pts, thr, rs, re, robust=True)
        big = (e - s) >= n_min
        s, e = s[big], e[big]
        if s.shape[0] == 0:
            return None
        idx, label, ofs = concat_ranges(s, e)
        eps = eps0 + p.eps_per_m * pts.r
        inliers, line_of = ransac_groups(
            pts.x,
            pts.y,
            eps,
            idx,
            label,
            ofs,
            e - s,
            n_min=n_min,
            trials=ransac_trials(p.s, p.e),
            rounds=p.max_rounds,
            rng=rng,
        )
        return eps, inliers, line_of

    def _segment(self, ranges: np.ndarray, angles: np.ndarray) -> list[Line]:
        p = self.params
        pts = self._points(ranges, angles, p.isolated_max)
        if pts.x.shape[0] == 0:
            return []
        # thresholds follow the scan's own range noise (dark or shiny surfaces, other scanners)
        sigma = range_noise(pts)
        eps0 = max(p.eps, p.noise_eps * sigma)
        d_max0 = max(p.d_max, p.noise_d_max * sigma)
        found = self._ransac(pts, self._rng(ranges), eps0, d_max0)
        if found is None:
            return []
        eps, inliers, line_of = found
        m, first, last = self._from_inliers(pts, inliers, line_of, eps)
        m, first, last = self._merge(pts, m, first, last)
        first, last = pts.pos[first], pts.pos[last]
        fit: Fit | None = None
        if p.extend:
            fit = Fit(m)
            m, first, last, grew = extend_lines(
                pts, m, first, last, fit, eps0, p.eps_per_m, p.extend_skip
            )
            if grew:
                fit = None
        if p.consolidate:
            tol = Tolerances.of(p, eps0)
            m, first, last, merged = consolidate(m, first, last, pts, ranges, angles, tol)
            if merged:
                fit = None
        return self._lines(pts, m, first, last, fit, grown=True)


class SplitSegmenter(_Base):
    """Pure recursive split (the paper's comparison): every subset is fitted as one line."""

    method = "split"
    merge = False

    def _segment(self, ranges: np.ndarray, angles: np.ndarray) -> list[Line]:
        pts = self._points(ranges, angles, self.params.isolated_max if self.merge else 0)
        if pts.x.shape[0] == 0:
            return []
        n_min = self._n_min(pts)
        thr = np.full(pts.r.shape, self.params.d_max)
        s, e = self._split(pts, thr, pts.run_start, pts.run_end, robust=False)
        big = (e - s) >= n_min
        s, e = s[big], e[big]
        if s.shape[0] == 0:
            return []
        idx, _, ofs = concat_ranges(s, e)
        m = moments(pts.x, pts.y, idx, ofs)
        first, last = s, e - 1
        if self.merge:
            return self._lines(pts, *self._merge(pts, m, first, last))
        return self._lines(pts, m, first, last)


class SplitMergeSegmenter(SplitSegmenter):
    """Classic split-and-merge: lone outliers dropped, the pure split, then neighbouring
    collinear lines merged."""

    method = "split-merge"
    merge = True


class RansacSegmenter(_Base):
    """Sequential RANSAC over the whole scan, pairs drawn locally, contiguous pieces kept."""

    method = "ransac"

    def _segment(self, ranges: np.ndarray, angles: np.ndarray) -> list[Line]:
        p = self.params
        pts = self._points(ranges, angles, 0)
        if pts.x.shape[0] == 0:
            return []
        n_min = self._n_min(pts)
        if pts.x.shape[0] < n_min:
            return []
        eps = p.eps + p.eps_per_m * pts.r
        gap_beams = self._counts(pts.step)[1]

        def piece_breaks(c: np.ndarray) -> np.ndarray:
            b = breaks(pts.x[c], pts.y[c], pts.r[c], pts.theta[c], self._lam, p.gap_sigma)
            return b | (np.diff(c) > gap_beams + 1)

        inliers, line_of = sequential_ransac(
            pts.x,
            pts.y,
            eps,
            piece_breaks,
            n_min=n_min,
            trials=ransac_trials(p.s, p.e_scan),
            window=2 * n_min,
            rng=self._rng(ranges),
        )
        m, first, last = self._from_inliers(pts, inliers, line_of)
        return self._lines(pts, m, first, last)


_CLASSES: dict[str, type[_Base]] = {
    "hybrid": HybridSegmenter,
    "split": SplitSegmenter,
    "split-merge": SplitMergeSegmenter,
    "ransac": RansacSegmenter,
}


def make_segmenter(
    method: str = "hybrid",
    *,
    seed: int = 0,
    rng: np.random.Generator | int | None = None,
    **params: object,
) -> Segmenter:
    """A segmenter by method name (one of :data:`METHODS`).

    ``seed`` (int >= 0) is the base seed of the RANSAC draws; each scan's draws are seeded by the
    base seed and the scan's own beams, so the same scan gives the same lines wherever and
    whenever it is segmented. ``rng`` is the older spelling: an int is the base seed, a Generator
    gives one. ``params`` override :class:`~segmenter.params.Params` fields.
    """
    cls = _CLASSES.get(method)
    if cls is None:
        raise SegmenterError(f"unknown method {method!r}; choose one of {', '.join(METHODS)}")
    if isinstance(rng, np.random.Generator):
        seed = int(rng.integers(0, 2**32))
    elif rng is not None:
        seed = rng
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise SegmenterError(f"seed must be an int >= 0, got {seed!r}")
    return cls(Params.from_kwargs(**params), int(seed))
