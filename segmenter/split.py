"""Recursive split of runs at the point farthest from the chord, all segments at once.

Each pass handles every still-open segment with a few array operations (no per-point Python):
signed distances of all their points to their chords, the farthest qualifying point per segment
(``np.maximum.reduceat``), and the two halves that share that vertex.
"""

from __future__ import annotations

import numpy as np


def concat_ranges(start: np.ndarray, end: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Indices of ``[start[k], end[k])`` for all k, concatenated.

    Returns ``(idx, label, offset)``: ``idx`` ``(T,)`` the point indices, ``label`` ``(T,)`` the
    segment ``k`` of each, ``offset`` ``(K,)`` where segment ``k`` begins in ``idx``.
    Every segment must be non-empty.
    """
    lens = end - start
    offset = lens.cumsum() - lens
    k = np.arange(lens.shape[0])
    label = k.repeat(lens)
    idx = np.arange(label.shape[0]) + (start - offset).repeat(lens)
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

    ``threshold`` ``(P,)`` m is the split distance at each point. A point is a split vertex when
    it is the farthest from its segment's chord among points beyond their threshold; with
    ``robust`` only points that have a neighbour beyond the threshold on the same side count, so
    an isolated outlier never splits. The vertex ends one half and starts the other.
    Returns the final ``(start, end)`` sorted by start.

    The scan is kept as one polyline: a boolean vertex mark per point (segment ends and split
    vertices); each pass measures every point against the chord of the polyline edge it lies on
    and marks at most one new vertex per edge. Points outside the given segments never count.
    """
    n = x.shape[0]
    if start.shape[0] == 0:
        return start, end
    vert = np.zeros(n, dtype=bool)
    vert[start] = True
    vert[end - 1] = True
    vert[0] = True  # so every point lies on an edge (points outside segments never count)
    mark = np.zeros(n + 1, dtype=np.int8)
    mark[start] = 1
    mark[end] -= 1
    alive = np.cumsum(mark[:-1]) > 0
    thr = np.where(alive, threshold, np.inf)
    nthr = -thr
    q = np.zeros(n, dtype=bool)
    bound = np.empty(0, dtype=np.intp)
    while True:
        v = vert.nonzero()[0]
        k = v.shape[0]
        if bound.shape[0] != k + 1:
            bound = np.empty(k + 1, dtype=np.intp)
        bound[:k] = v
        bound[k] = n
        lens = bound[1:] - v
        b = bound[1:].copy()
        b[-1] = v[-1]
        xa = x[v]
        ya = y[v]
        nx = ya - y[b]
        ny = x[b] - xa
        inv = 1.0 / np.maximum(np.hypot(nx, ny), 1e-12)
        nx *= inv
        ny *= inv
        c = nx * xa + ny * ya
        d = x * nx.repeat(lens) + y * ny.repeat(lens) - c.repeat(lens)
        if robust:
            pos = d > thr
            neg = d < nthr
            pair = (pos[1:] & pos[:-1]) | (neg[1:] & neg[:-1])
            q[1:] = pair
            q[:-1] |= pair
        else:
            q = (d > thr) | (d < nthr)
        score = np.abs(d)
        score *= q
        smax = np.maximum.reduceat(score, v)
        hit = ((score == smax.repeat(lens)) & q).nonzero()[0]
        if hit.shape[0] == 0:
            break
        vert[hit] = True
    v = vert.nonzero()[0]
    # edges between consecutive vertices of one segment (not from one segment to the next)
    a = v[:-1]
    b = v[1:]
    seg = np.searchsorted(start, v, side="right")
    keep = alive[a] & alive[b] & (seg[:-1] == seg[1:])
    return a[keep], b[keep] + 1
