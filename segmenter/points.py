"""From a scan to points: validity, Cartesian coordinates, runs of consecutive valid beams.

Everything is vectorised over the beams; the cos/sin of the beam angles are cached per geometry.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from driver.errors import SegmenterError


class GeometryCache:
    """Caches ``cos``/``sin`` of the last beam-angle array seen (one geometry at a time)."""

    __slots__ = ("_angles", "_ref", "cos", "sin")

    def __init__(self) -> None:
        self._ref: np.ndarray | None = None
        self._angles: np.ndarray = np.empty(0)
        self.cos: np.ndarray = np.empty(0)
        self.sin: np.ndarray = np.empty(0)

    def update(self, angles: np.ndarray) -> np.ndarray:
        """Make ``cos``/``sin`` match ``angles`` ``(N,)`` rad; return the cached float64 angles."""
        if angles is self._ref and angles.shape == self._angles.shape:
            return self._angles
        if angles.shape != self._angles.shape or np.count_nonzero(angles != self._angles):
            a = np.array(angles, dtype=np.float64, copy=True)
            if not np.all(np.isfinite(a)):
                raise SegmenterError("beam angles must be finite")
            self._angles = a
            self.cos = np.cos(a)
            self.sin = np.sin(a)
        self._ref = angles
        return self._angles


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
    r_all = r_in.astype(np.float64, copy=False)
    valid = (r_all >= range_min) & (r_all < range_max)
    beam = valid.nonzero()[0]
    r = r_all[beam]
    theta = theta_all[beam]
    x = r * cache.cos[beam]
    y = r * cache.sin[beam]
    lam = math.radians(gap_lambda_deg)
    n = beam.shape[0]
    step = scan_step(theta_all)
    full = (beam, x, y, r, theta)
    pos = np.arange(n)
    if n == 0:
        e = np.empty(0, dtype=np.intp)
        return Points(beam, x, y, r, theta, e, e, step, *full, pos)
    brk = breaks(x, y, r, theta, lam, gap_sigma)
    start, end = _runs(brk, n)
    if isolated_max > 0:
        lens = end - start
        short = lens <= isolated_max
        if np.count_nonzero(short):
            keep = np.empty(n, dtype=bool)
            keep.fill(True)
            for j in range(isolated_max):
                sj = short & (lens > j)
                keep[start[sj] + j] = False
            pos = keep.nonzero()[0]
            n = pos.shape[0]
            if n == 0:
                e = np.empty(0, dtype=np.intp)
                return Points(beam[pos], x[pos], y[pos], r[pos], theta[pos], e, e, step, *full, e)
            # breaks between kept neighbours: as before, except across the dropped points
            nb = brk[pos[:-1]]
            ji = ((pos[1:] - pos[:-1]) > 1).nonzero()[0]
            ia, ib = pos[ji], pos[ji + 1]
            nb[ji] = _gap_breaks(
                x[ia], y[ia], r[ia], theta[ia], x[ib], y[ib], r[ib], theta[ib], lam, gap_sigma
            )
            beam, x, y, r, theta = beam[pos], x[pos], y[pos], r[pos], theta[pos]
            start, end = _runs(nb, n)
    return Points(beam, x, y, r, theta, start, end, step, *full, pos)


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
    last = pts.x.shape[0] - 1
    c = np.empty(2 * k, dtype=np.intp)
    np.subtract(e, 1, out=c[:k])
    c[k:] = s
    b = c + np.repeat(np.array((-1, 1)), k)
    np.maximum(b, 0, out=b)
    a = c + np.repeat(np.array((-reach, reach)), k)
    np.maximum(a, 0, out=a)
    np.minimum(a, last, out=a)
    x, y = pts.x, pts.y
    xa, ya = x[a], y[a]
    dx = x[b] - xa
    dy = y[b] - ya
    off = np.abs(dx * (y[c] - ya) - dy * (x[c] - xa)) > tol[c] * np.hypot(dx, dy)
    return s + (off[k:] & ok), e - (off[:k] & ok)
