"""Recursive split of runs at the point farthest from the chord, all segments at once.

Each pass handles every still-open segment with a few array operations (no per-point Python):
signed distances of all their points to their chords, the farthest qualifying point per segment
(``np.maximum.reduceat``), and the two halves that share that vertex.
"""

from __future__ import annotations

import numpy as np

# constant rows, grown on demand: (0) -inf, 0, -inf, 0, ... (1) 0.0, 1.0, 2.0, ...
_PATTERN: list[np.ndarray] = [np.empty((2, 0))]


def _pattern(m: int) -> np.ndarray:
    """``(2, m)`` read-only: row 0 ``-inf`` at even and ``0`` at odd places, row 1 ``0..m-1``."""
    p = _PATTERN[0]
    if p.shape[1] < m:
        size = max(m, 2 * p.shape[1], 64)
        p = np.empty((2, size))
        p[0, 0::2] = -np.inf
        p[0, 1::2] = 0.0
        p[1] = np.arange(size)
        p.flags.writeable = False
        _PATTERN[0] = p
    return p[:, :m]


# 0, 1, 2, ... (intp), grown on demand
_IOTA: list[np.ndarray] = [np.empty(0, dtype=np.intp)]


def _iota(m: int) -> np.ndarray:
    """``(m,)`` read-only ``0..m-1`` (intp)."""
    a = _IOTA[0]
    if a.shape[0] < m:
        a = np.arange(max(m, 2 * a.shape[0], 1024))
        a.flags.writeable = False
        _IOTA[0] = a
    return a[:m]


def concat_ranges(start: np.ndarray, end: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Indices of ``[start[k], end[k])`` for all k, concatenated.

    Returns ``(idx, label, offset)``: ``idx`` ``(T,)`` the point indices, ``label`` ``(T,)`` the
    segment ``k`` of each, ``offset`` ``(K,)`` where segment ``k`` begins in ``idx``.
    Every segment must be non-empty.
    """
    lens = end - start
    k = lens.shape[0]
    if k == 0:
        e = np.empty(0, dtype=np.intp)
        return e, e, e
    label = _iota(k).repeat(lens)
    # segment k begins where the label steps (every segment is non-empty): no cumsum
    offset = np.empty(k, dtype=np.intp)
    offset[0] = 0
    np.add((label[1:] > label[:-1]).nonzero()[0], 1, out=offset[1:])
    idx = _iota(label.shape[0]) + (start - offset).repeat(lens)
    return idx, label, offset


def split(
    x: np.ndarray,
    y: np.ndarray,
    threshold: np.ndarray,
    start: np.ndarray,
    end: np.ndarray,
    *,
    robust: bool,
) -> tuple[np.ndarray, np.ndarray]:
    """Split segments ``[start, end)`` of the points ``(x, y)`` until every one is straight.

    The segments are non-empty, sorted and disjoint. ``threshold`` ``(P,)`` m is the split
    distance at each point. A point is a split vertex when it is the farthest from its segment's
    chord among points beyond their threshold; with ``robust`` only points that have a neighbour
    beyond the threshold on the same side count, so an isolated outlier never splits. The vertex
    ends one half and starts the other. Returns the final ``(start, end)`` sorted by start.

    The scan is kept as one polyline: a boolean vertex mark per point (segment ends and split
    vertices); each pass measures every point against the chord of the polyline edge it lies on
    and marks at most one new vertex per edge. Points outside the given segments never count.
    """
    n = x.shape[0]
    k = start.shape[0]
    if k == 0:
        return start, end
    # vertex marks, and one past the last point (so the vertices bound every edge)
    vert = np.zeros(n + 1, dtype=bool)
    vert[start] = True
    vert[end - 1] = True
    vert[0] = True  # so every point lies on an edge (points outside segments never count)
    vert[n] = True
    # the scan cut at the segments' bounds: gap, segment, gap, ... (2k + 1 pieces, some empty);
    # per point -inf in a gap, 0 in a segment (row 0), and the number of its piece (row 1)
    bound = np.empty(2 * k + 2, dtype=np.intp)
    bound[0] = 0
    bound[1:-1:2] = start
    bound[2:-1:2] = end
    bound[-1] = n
    lens = bound[1:] - bound[:-1]
    piece = _pattern(2 * k + 1).repeat(lens, axis=1)
    thr = threshold - piece[0]  # inf outside the segments
    nthr = piece[0] - threshold  # -thr
    # the points (2, n + 1): x, y and a dummy point (the last edge's chord ends there; that edge
    # holds only the last vertex, at distance 0, and points outside the segments)
    xy = np.empty((2, n + 1))
    xy[0, :n] = x
    xy[1, :n] = y
    xy[:, n] = 0.0
    yx = xy[::-1, :n]
    q = np.zeros(n, dtype=bool)
    while True:
        w = vert.nonzero()[0]
        v = w[:-1]
        k = v.shape[0]
        # edge j: from vertex j to the point before vertex j + 1, its chord from vertex j to
        # vertex j + 1. Rows of h: the unit normal (ny, -nx) = (xb - xa, yb - ya) / length and
        # the offset c = nx xa + ny ya = ny ya - (-nx) xa (exactly the same floats)
        lens = w[1:] - v
        g = xy.take(w, axis=1)
        h = np.empty((3, k))
        hn = h[:2]
        np.subtract(g[:, 1:], g[:, :-1], out=hn)
        inv = np.hypot(h[1], h[0])
        np.maximum(inv, 1e-12, out=inv)
        np.divide(1.0, inv, out=inv)
        hn *= inv
        p = g[::-1, :-1]
        p *= hn
        np.subtract(p[0], p[1], out=h[2])
        hr = h.repeat(lens, axis=1)
        # d = x nx + y ny - c
        p = hr[:2]
        p *= yx
        d = p[0] - p[1]
        d -= hr[2]
        score = np.abs(d)
        if robust:
            pos = d > thr
            neg = d < nthr
            pair = pos[1:] & pos[:-1]
            pair |= neg[1:] & neg[:-1]
            q[1:] = pair
            q[:-1] |= pair
        else:
            q = score > thr
        score *= q
        smax = np.maximum.reduceat(score, v)
        hit = smax.repeat(lens)
        hit = ((score == hit) & q).nonzero()[0]
        if hit.shape[0] == 0:
            break
        vert[hit] = True
    # edges between consecutive vertices of one segment (not from one segment to the next)
    a = v[:-1]
    b = v[1:]
    lab = piece[1][v]
    keep = lab[:-1] == lab[1:]
    return a[keep], b[keep] + 1
