"""From a scan to points: validity, Cartesian coordinates, runs of consecutive valid beams.

Everything is vectorised over the beams. Per geometry (the beam angles, the same every scan) the
cos/sin of the angles and the sines of the breakpoint rule for every beam pair close enough to
matter are computed once, so a scan costs a few gathers and a handful of arithmetic ops (on this
kind of machine the number of distinct numpy operations per scan matters more than the sizes).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .errors import SegmenterError

_MAX_TABLE = 1 << 20  # entries of one gap-sine table; beyond it the sines are computed per scan


class GapTables:
    """The sines of the breakpoint rule per beam pair, for one geometry and one ``lam`` (rad).

    For beams ``a < b = a + g`` with ``dth = |theta[b] - theta[a]|``: ``num[g * N + a] =
    sin(dth)`` and ``den[g * N + a] = sin(max(lam - dth, 1e-3))`` (``N`` beams, ``(G + 2) * N``
    float64 each); ``num`` is NaN where ``dth >= lam`` (always a break) and in the rows
    ``g = 0`` (unused) and ``g = G + 1`` (every larger gap is clipped to it).
    """

    __slots__ = ("den", "lam", "last_gap", "n", "num")

    def __init__(self, theta: np.ndarray, lam: float, rows: int) -> None:
        n = theta.shape[0]
        self.lam = lam
        self.n = n
        self.last_gap = rows - 1
        self.num = np.full(rows * n, np.nan)
        self.den = np.ones(rows * n)
        for g in range(1, rows - 1):
            dth = np.abs(theta[g:] - theta[:-g])
            num = np.sin(dth)
            num[dth >= lam] = np.nan
            self.num[g * n : g * n + n - g] = num
            self.den[g * n : g * n + n - g] = np.sin(np.maximum(lam - dth, 1e-3))


def _gap_rows(theta: np.ndarray, lam: float) -> int:
    """Rows ``G + 2`` of the gap tables of monotonic ``theta`` (rad), 0 when not worth it."""
    n = theta.shape[0]
    d = theta[1:] - theta[:-1]
    if n < 2 or not (np.all(d > 0) or np.all(d < 0)):
        return 0
    # dth grows with the gap g on monotonic angles: the first g at which every pair is >= lam
    g = 1
    while g < n and (g + 2) * n <= _MAX_TABLE:
        if np.all(np.abs(theta[g:] - theta[:-g]) >= lam):
            return g + 1
        g += 1
    return g + 1 if g >= n else 0


class GeometryCache:
    """Per-geometry constants of the last beam-angle array seen (one geometry at a time).

    ``cos``/``sin`` ``(N,)`` of the angles, ``step`` rad (:func:`scan_step`), ``index``
    ``(N,)`` read-only ``0..N-1``, and the :class:`GapTables` per ``lam`` (:meth:`gaps`).
    """

    __slots__ = ("_angles", "_gaps", "_ref", "cos", "index", "sin", "step")

    def __init__(self) -> None:
        self._ref: np.ndarray | None = None
        self._angles: np.ndarray = np.empty(0)
        self._gaps: dict[float, GapTables | None] = {}
        self.cos: np.ndarray = np.empty(0)
        self.sin: np.ndarray = np.empty(0)
        self.index: np.ndarray = np.empty(0, dtype=np.intp)
        self.step = 0.0

    def update(self, angles: np.ndarray) -> np.ndarray:
        """Make the constants match ``angles`` ``(N,)`` rad; return the cached float64 angles."""
        if angles is self._ref and angles.shape == self._angles.shape:
            return self._angles
        # a - b == 0 exactly when a == b (finite); NaN/inf differ and are refused below
        if angles.shape != self._angles.shape or np.count_nonzero(angles - self._angles):
            a = np.array(angles, dtype=np.float64, copy=True)
            if not np.all(np.isfinite(a)):
                raise SegmenterError("beam angles must be finite")
            self._angles = a
            self._gaps = {}
            self.cos = np.cos(a)
            self.sin = np.sin(a)
            self.index = np.arange(a.shape[0])
            self.index.flags.writeable = False
            self.step = scan_step(a)
        self._ref = angles
        return self._angles

    def gaps(self, lam: float) -> GapTables | None:
        """The gap tables for ``lam`` rad (None when the angles are not monotonic, or the tables
        would be too large: then the breakpoint rule is computed from the angles per scan)."""
        try:
            return self._gaps[lam]
        except KeyError:
            rows = _gap_rows(self._angles, lam)
            t = GapTables(self._angles, lam, rows) if rows else None
            self._gaps[lam] = t
            return t


@dataclass(frozen=True, eq=False)
class Points:
    """The valid beams of one scan, in beam order (``P`` points).

    ``beam`` ``(P,)`` int: index into the input arrays; ``x``, ``y``, ``r`` ``(P,)`` float64 m;
    ``theta`` ``(P,)`` rad. Runs of consecutive valid beams are ``[run_start[k], run_end[k])``.
    ``step`` is the angular step of the input (rad). ``all_*`` are every valid beam, the
    isolated points (which are not in ``beam``) included; ``pos`` ``(P,)`` is where each point
    is in them.
    """

    beam: np.ndarray
    x: np.ndarray
    y: np.ndarray
    r: np.ndarray
    theta: np.ndarray
    run_start: np.ndarray
    run_end: np.ndarray
    step: float
    all_beam: np.ndarray
    all_x: np.ndarray
    all_y: np.ndarray
    all_r: np.ndarray
    all_theta: np.ndarray
    pos: np.ndarray


def check_input(ranges: np.ndarray, angles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Validate shapes: two ``(N,)`` arrays of the same length; return them as ndarrays."""
    r = np.asarray(ranges)
    a = np.asarray(angles)
    if r.ndim != 1 or a.shape != r.shape:
        raise SegmenterError(
            f"ranges and angles must be 1-D arrays of the same length, got {r.shape} and {a.shape}"
        )
    if r.dtype.kind not in "fiu" or a.dtype.kind not in "fiu":
        raise SegmenterError("ranges and angles must be numeric arrays")
    return r, a


def scan_step(angles: np.ndarray) -> float:
    """The beam spacing ``|angles[1] - angles[0]|`` in rad (0 for fewer than two beams)."""
    if angles.shape[0] < 2:
        return 0.0
    return abs(float(angles[1] - angles[0]))


def breaks(
    x: np.ndarray, y: np.ndarray, r: np.ndarray, theta: np.ndarray, lam: float, sigma: float
) -> np.ndarray:
    """``(P-1,)`` bool: True where points ``k`` and ``k+1`` belong to different runs.

    Adaptive breakpoint rule: a gap is allowed up to ``r * sin(dth) / sin(lam - dth) + sigma``,
    the spacing of two beams ``dth`` apart on a wall seen at incidence ``90 deg - lam``.
    """
    return _gap_breaks(
        x[:-1], y[:-1], r[:-1], theta[:-1], x[1:], y[1:], r[1:], theta[1:], lam, sigma
    )


def _gap_breaks(
    xa: np.ndarray,
    ya: np.ndarray,
    ra: np.ndarray,
    ta: np.ndarray,
    xb: np.ndarray,
    yb: np.ndarray,
    rb: np.ndarray,
    tb: np.ndarray,
    lam: float,
    sigma: float,
) -> np.ndarray:
    dx = xb - xa
    dy = yb - ya
    dth = np.abs(tb - ta)
    thr = np.minimum(ra, rb) * np.sin(dth) / np.sin(np.maximum(lam - dth, 1e-3)) + sigma
    return (dx * dx + dy * dy > thr * thr) | (dth >= lam)


def _table_breaks(
    beam: np.ndarray, x: np.ndarray, y: np.ndarray, r: np.ndarray, t: GapTables, sigma: float
) -> np.ndarray:
    """:func:`breaks` of the points at ``beam`` ``(P,)`` with the sines from the tables ``t``
    (the same floats as computed from the angles, so the same result)."""
    i = beam[1:] - beam[:-1]
    np.minimum(i, t.last_gap, out=i)
    i *= t.n
    i += beam[:-1]
    dx = x[1:] - x[:-1]
    dy = y[1:] - y[:-1]
    thr = np.minimum(r[:-1], r[1:]) * t.num[i] / t.den[i] + sigma
    dx *= dx
    dy *= dy
    dx += dy
    # NaN thresholds (dth >= lam) compare False: always a break
    return ~(dx <= thr * thr)


def _runs(brk: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    cut = brk.nonzero()[0]
    k = cut.shape[0]
    start = np.empty(k + 1, dtype=np.intp)
    start[0] = 0
    np.add(cut, 1, out=start[1:])
    end = np.empty(k + 1, dtype=np.intp)
    end[:k] = start[1:]
    end[k] = n
    return start, end


def _breaks_of(
    beam: np.ndarray,
    x: np.ndarray,
    y: np.ndarray,
    r: np.ndarray,
    theta: np.ndarray,
    lam: float,
    sigma: float,
    tables: GapTables | None,
) -> np.ndarray:
    """:func:`breaks` of the points, from the geometry's tables when there are some."""
    if tables is None:
        return breaks(x, y, r, theta, lam, sigma)
    return _table_breaks(beam, x, y, r, tables, sigma)


def prepare(
    ranges: np.ndarray,
    angles: np.ndarray,
    cache: GeometryCache,
    *,
    range_min: float,
    range_max: float,
    gap_lambda_deg: float,
    gap_sigma: float,
    isolated_max: int,
) -> Points:
    """Valid beams of a scan as points with their runs.

    Runs of at most ``isolated_max`` points (a spurious return, a mixed pixel between two depth
    levels: points far from both neighbours) are dropped and the runs recomputed, so a wall is
    not cut by them. Longer runs in front of a wall (a post, a chair leg seen by two beams) stay:
    they are real occluders.
    """
    r_in, a_in = check_input(ranges, angles)
    theta_all = cache.update(a_in)
    lam = math.radians(gap_lambda_deg)
    tables = cache.gaps(lam)
    r_all = r_in.astype(np.float64, copy=False)
    valid = r_all >= range_min
    valid &= r_all < range_max
    beam = valid.nonzero()[0]
    r = r_all[beam]
    theta = theta_all[beam]
    x = cache.cos[beam]
    x *= r
    y = cache.sin[beam]
    y *= r
    n = beam.shape[0]
    step = cache.step
    full = (beam, x, y, r, theta)
    pos = cache.index[:n]
    if n == 0:
        e = np.empty(0, dtype=np.intp)
        return Points(beam, x, y, r, theta, e, e, step, *full, pos)
    start, end = _runs(_breaks_of(beam, x, y, r, theta, lam, gap_sigma, tables), n)
    if isolated_max > 0:
        lens = end - start
        long = lens > isolated_max
        if np.count_nonzero(long) != long.shape[0]:
            # the points of the short runs dropped; the breaks between the kept ones computed
            # again (between former neighbours they are as before)
            pos = long.repeat(lens).nonzero()[0]
            n = pos.shape[0]
            beam, x, y, r, theta = beam[pos], x[pos], y[pos], r[pos], theta[pos]
            if n == 0:
                e = np.empty(0, dtype=np.intp)
                return Points(beam, x, y, r, theta, e, e, step, *full, pos)
            start, end = _runs(_breaks_of(beam, x, y, r, theta, lam, gap_sigma, tables), n)
    return Points(beam, x, y, r, theta, start, end, step, *full, pos)


_TRIM_STEPS: dict[int, tuple[np.ndarray, np.ndarray]] = {}


def _trim_steps(reach: int) -> tuple[np.ndarray, np.ndarray]:
    """``(3, 1)`` offsets of the points c, b, a from a run's end and from its start."""
    got = _TRIM_STEPS.get(reach)
    if got is None:
        got = (np.array(((1,), (2,), (reach + 1,))), np.array(((0,), (1,), (reach,))))
        _TRIM_STEPS[reach] = got
    return got


def trim_run_ends(pts: Points, tol: np.ndarray, reach: int = 4) -> tuple[np.ndarray, np.ndarray]:
    """Runs without an outlier at either end (a spurious return or mixed pixel at a run's end).

    The end point of a run of more than ``reach + 1`` points is dropped when it lies farther than
    ``tol`` ``(P,)`` m from the line through the points 1 and ``reach`` places inside. Returns the
    new ``(run_start, run_end)`` (the dropped points stay in ``pts``, outside every run).
    """
    s, e = pts.run_start, pts.run_end
    k = s.shape[0]
    ok = (e - s) > reach + 1
    if not np.count_nonzero(ok):
        return s, e
    # point indices (3, 2, k): the end point c, the points b 1 and a `reach` places inside;
    # [:, 0] at the runs' ends, [:, 1] at their starts. Only runs that are ok count: for them
    # every index is inside the run (P > reach + 1, so a negative one of another run is valid)
    back, ahead = _trim_steps(reach)
    i = np.empty((3, 2, k), dtype=np.intp)
    np.subtract(e, back, out=i[:, 0])
    np.add(s, ahead, out=i[:, 1])
    np.minimum(i, pts.x.shape[0] - 1, out=i)
    i = i.reshape(3, 2 * k)
    xs = pts.x[i]
    ys = pts.y[i]
    # (c - a, b - a) per coordinate; the cross product (b - a) x (c - a) and |b - a|
    dx = xs[:2] - xs[2]
    dy = ys[:2] - ys[2]
    cross = dx * dy[::-1]
    off = np.abs(cross[1] - cross[0]) > tol[i[0]] * np.hypot(dx[1], dy[1])
    off = off.reshape(2, k)
    off &= ok
    return s + off[1], e - off[0]
