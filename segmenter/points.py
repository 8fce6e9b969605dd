"""From a scan to points: validity, Cartesian coordinates, runs of consecutive valid beams.

Per geometry (the beam angles, the same every scan) the cos/sin of the angles and the sines of
the breakpoint rule for every beam pair close enough to matter are computed once with numpy
(:class:`GeometryCache`); per scan, compiled loops (:func:`scan_points`) make the points and runs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from scanseg.jit import kernel

from .errors import SegmenterError
from .fit import add_point, fit_row

_MAX_TABLE = 1 << 20  # entries of one gap-sine table; beyond it the sines are computed per scan
_NO_TABLE = np.empty(0)

#: A geometry as the kernels take it: ``(theta, cos, sin, num, den, last_gap)``, the float64
#: angles ``(N,)`` rad, their cos / sin and the gap tables (:meth:`GeometryCache.geometry`).
Geometry = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, int]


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


@dataclass(frozen=True, eq=False)
class AngleTables:
    """The constants of one beam-angle array: ``angles`` ``(N,)`` float64 rad (a copy), their
    ``cos``/``sin``, ``step`` rad (:func:`scan_step`) and the :class:`GapTables` per ``lam``
    rad, made on demand (``gaps``)."""

    angles: np.ndarray
    cos: np.ndarray
    sin: np.ndarray
    step: float
    gaps: dict[float, GapTables | None]

    @classmethod
    def of(cls, angles: np.ndarray) -> AngleTables:
        a = np.array(angles, dtype=np.float64, copy=True)
        if not np.all(np.isfinite(a)):
            raise SegmenterError("beam angles must be finite")
        return cls(a, np.cos(a), np.sin(a), scan_step(a), {})

    def gap_tables(self, lam: float) -> GapTables | None:
        """The gap tables for ``lam`` rad (None when the angles are not monotonic, or the tables
        would be too large: then the breakpoint rule is computed from the angles per scan)."""
        try:
            return self.gaps[lam]
        except KeyError:
            rows = _gap_rows(self.angles, lam)
            t = GapTables(self.angles, lam, rows) if rows else None
            self.gaps[lam] = t
            return t


class GeometryCache:
    """The :class:`AngleTables` of the last beam-angle array seen (one geometry at a time).

    Safe to share between threads: a new geometry is built whole and then swapped in with one
    assignment, and every call works on the tables it took at its start.
    """

    __slots__ = ("_last",)

    def __init__(self) -> None:
        #: (the angles array last passed, its tables)
        self._last: tuple[np.ndarray | None, AngleTables] = (None, AngleTables.of(np.empty(0)))

    def update(self, angles: np.ndarray) -> AngleTables:
        """The tables of ``angles`` ``(N,)`` rad (those kept when the values are the same)."""
        ref, t = self._last
        if angles is ref and angles.shape == t.angles.shape:
            return t
        # a - b == 0 exactly when a == b (finite); NaN/inf differ and are refused by of()
        if angles.shape != t.angles.shape or np.count_nonzero(angles - t.angles):
            t = AngleTables.of(angles)
        self._last = (angles, t)
        return t

    def gaps(self, lam: float) -> GapTables | None:
        """:meth:`AngleTables.gap_tables` of the last geometry."""
        return self._last[1].gap_tables(lam)

    def geometry(self, angles: np.ndarray, lam: float) -> tuple[Geometry, float]:
        """The :data:`Geometry` of ``angles`` ``(N,)`` rad with the gap tables for ``lam`` rad
        (empty arrays and 0 without tables), and the angles' step (rad)."""
        t = self.update(angles)
        g = t.gap_tables(lam)
        num, den, last_gap = (_NO_TABLE, _NO_TABLE, 0) if g is None else (g.num, g.den, g.last_gap)
        return (t.angles, t.cos, t.sin, num, den, last_gap), t.step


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


@kernel
def breaks(
    x: np.ndarray, y: np.ndarray, r: np.ndarray, theta: np.ndarray, lam: float, sigma: float
) -> np.ndarray:
    """``(P-1,)`` bool: True where points ``k`` and ``k+1`` belong to different runs.

    Adaptive breakpoint rule: a gap is allowed up to ``r * sin(dth) / sin(lam - dth) + sigma``,
    the spacing of two beams ``dth`` apart on a wall seen at incidence ``90 deg - lam``.
    """
    n = x.shape[0]
    out = np.empty(max(n - 1, 0), dtype=np.bool_)
    for k in range(n - 1):
        dx = x[k + 1] - x[k]
        dy = y[k + 1] - y[k]
        dth = abs(theta[k + 1] - theta[k])
        thr = min(r[k], r[k + 1]) * math.sin(dth) / math.sin(max(lam - dth, 1e-3)) + sigma
        out[k] = dx * dx + dy * dy > thr * thr or dth >= lam
    return out


@kernel
def _breaks_of(
    beam: np.ndarray,
    x: np.ndarray,
    y: np.ndarray,
    r: np.ndarray,
    theta: np.ndarray,
    lam: float,
    sigma: float,
    num: np.ndarray,
    den: np.ndarray,
    last_gap: int,
    n_beams: int,
) -> np.ndarray:
    """:func:`breaks`, with the sines from the geometry's tables ``num`` / ``den`` (see
    :class:`GapTables`; NaN: always a break) when there are some (the same floats)."""
    if num.shape[0] == 0:
        return breaks(x, y, r, theta, lam, sigma)
    n = x.shape[0]
    out = np.empty(max(n - 1, 0), dtype=np.bool_)
    for k in range(n - 1):
        i = min(beam[k + 1] - beam[k], last_gap) * n_beams + beam[k]
        dx = x[k + 1] - x[k]
        dy = y[k + 1] - y[k]
        thr = min(r[k], r[k + 1]) * num[i] / den[i] + sigma
        out[k] = not dx * dx + dy * dy <= thr * thr
    return out


@kernel
def _runs(brk: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """``(start, end)`` of the runs of ``n`` points cut at the breaks ``brk`` ``(n-1,)``."""
    k = 1
    for i in range(n - 1):
        k += brk[i]
    start = np.empty(k, dtype=np.intp)
    end = np.empty(k, dtype=np.intp)
    start[0] = 0
    j = 0
    for i in range(n - 1):
        if brk[i]:
            end[j] = i + 1
            j += 1
            start[j] = i + 1
    end[k - 1] = n
    return start, end


@kernel
def scan_points(
    ranges: np.ndarray,
    geo: Geometry,
    range_min: float,
    range_max: float,
    lam: float,
    sigma: float,
    isolated_max: int,
) -> tuple[
    np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray
]:
    """Valid beams of a scan as points with their runs.

    ``ranges`` ``(N,)`` m of the beams of the :data:`Geometry` ``geo``. Returns ``(beam, x, y,
    r, theta, pos, run_start, run_end)``: every valid beam (``range_min <= r < range_max``) as
    ``(A,)`` arrays, ``pos`` ``(P,)`` the points kept among them and the runs ``[run_start,
    run_end)`` of the kept points. Runs of at most ``isolated_max`` points (a spurious return,
    a mixed pixel between two depth levels: points far from both neighbours) are dropped and
    the runs recomputed, so a wall is not cut by them. Longer runs in front of a wall (a post,
    a chair leg seen by two beams) stay: they are real occluders.
    """
    theta, cos, sin, num, den, last_gap = geo
    n_beams = ranges.shape[0]
    n = 0
    for i in range(n_beams):
        v = ranges[i]
        n += v >= range_min and v < range_max
    beam = np.empty(n, dtype=np.intp)
    x = np.empty(n)
    y = np.empty(n)
    r = np.empty(n)
    th = np.empty(n)
    k = 0
    for i in range(n_beams):
        v = ranges[i]
        if v >= range_min and v < range_max:
            beam[k] = i
            r[k] = v
            th[k] = theta[i]
            x[k] = cos[i] * v
            y[k] = sin[i] * v
            k += 1
    pos = np.arange(n)
    if n == 0:
        e = np.empty(0, dtype=np.intp)
        return beam, x, y, r, th, pos, e, e
    start, end = _runs(_breaks_of(beam, x, y, r, th, lam, sigma, num, den, last_gap, n_beams), n)
    if isolated_max > 0:
        kept = 0
        for j in range(start.shape[0]):
            if end[j] - start[j] > isolated_max:
                kept += end[j] - start[j]
        if kept != n:
            # the points of the short runs dropped; the breaks between the kept ones computed
            # again (between former neighbours they are as before)
            pos = np.empty(kept, dtype=np.intp)
            k = 0
            for j in range(start.shape[0]):
                if end[j] - start[j] > isolated_max:
                    for i in range(start[j], end[j]):
                        pos[k] = i
                        k += 1
            if kept == 0:
                e = np.empty(0, dtype=np.intp)
                return beam, x, y, r, th, pos, e, e
            brk = _breaks_of(
                beam[pos], x[pos], y[pos], r[pos], th[pos], lam, sigma, num, den, last_gap, n_beams
            )
            start, end = _runs(brk, kept)
    return beam, x, y, r, th, pos, start, end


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
    """The :class:`Points` of a scan (:func:`scan_points`), for the numpy baseline and tests."""
    r_in, a_in = check_input(ranges, angles)
    lam = math.radians(gap_lambda_deg)
    geo, step = cache.geometry(a_in, lam)
    ab, ax, ay, ar, at, pos, start, end = scan_points(
        r_in.astype(np.float64, copy=False), geo, range_min, range_max, lam, gap_sigma, isolated_max
    )
    return Points(
        ab[pos], ax[pos], ay[pos], ar[pos], at[pos], start, end, step, ab, ax, ay, ar, at, pos
    )


@kernel
def trim_run_ends(
    x: np.ndarray,
    y: np.ndarray,
    run_start: np.ndarray,
    run_end: np.ndarray,
    tol: np.ndarray,
    reach: int = 8,
) -> tuple[np.ndarray, np.ndarray]:
    """Runs without an outlier at either end (a spurious return or mixed pixel at a run's end).

    The end point ``c`` of a run of more than 5 points is dropped when it lies farther than
    ``tol`` ``(P,)`` m from the total-least-squares line of the ``reach`` points next to it
    (fewer in a shorter run: all but ``c`` and the run's other end, at least 4). A fit, not the
    line through two of those points: with range noise a few cm the line through two points a
    few beams apart tilts by tens of degrees from one scan to the next, and an end point far
    off the wall then passes or not by chance. Returns the new ``(run_start, run_end)`` (the
    dropped points stay outside every run).
    """
    s = run_start.copy()
    e = run_end.copy()
    m = np.empty(6)
    for k in range(s.shape[0]):
        n = e[k] - s[k]
        if n <= 5:
            continue
        w = min(max(reach, 4), n - 2)
        for at_start in (False, True):
            if at_start:
                c, lo = run_start[k], run_start[k] + 1
            else:
                c, lo = run_end[k] - 1, run_end[k] - 1 - w
            m[:] = 0.0
            for i in range(lo, lo + w):
                add_point(m, x[i], y[i], 1.0)
            nc, ns, rho, _, _, _, _, _ = fit_row(m)
            if abs(x[c] * nc + y[c] * ns - rho) > tol[c]:
                if at_start:
                    s[k] += 1
                else:
                    e[k] -= 1
    return s, e
