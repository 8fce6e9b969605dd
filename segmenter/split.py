"""Recursive split of runs at the point farthest from the chord (compiled kernel piece)."""

from __future__ import annotations

import numpy as np

from .fit import hypot
from .jit import kernel


@kernel
def _split_vertices(
    x: np.ndarray,
    y: np.ndarray,
    threshold: np.ndarray,
    a: int,
    b: int,
    robust: bool,
    vert: np.ndarray,
    d: np.ndarray,
    q: np.ndarray,
) -> None:
    """Mark in ``vert`` the split vertices of the edge from point ``a`` to point ``b``.

    The points strictly between are measured against the chord ``a -> b``; those beyond their
    ``threshold`` qualify (with ``robust``, only when a neighbour on the same side does too);
    the farthest qualifying one (every one at that distance) is a vertex, and the two halves are
    split in turn. ``d`` and ``q`` are scratch arrays as long as ``x``.
    """
    stack = [(a, b)]
    while len(stack):
        a, b = stack.pop()
        if b - a < 2:
            continue
        xa, ya = x[a], y[a]
        h0 = x[b] - xa
        h1 = y[b] - ya
        inv = 1.0 / max(hypot(h1, h0), 1e-12)
        h0 *= inv
        h1 *= inv
        h2 = ya * h0 - xa * h1
        for k in range(a + 1, b):
            d[k] = h0 * y[k] - h1 * x[k] - h2
        best = 0.0
        if robust:
            for k in range(a + 1, b):
                q[k] = False
            for k in range(a + 1, b - 1):
                t0 = threshold[k]
                t1 = threshold[k + 1]
                if (d[k] > t0 and d[k + 1] > t1) or (d[k] < -t0 and d[k + 1] < -t1):
                    q[k] = True
                    q[k + 1] = True
        else:
            for k in range(a + 1, b):
                q[k] = abs(d[k]) > threshold[k]
        for k in range(a + 1, b):
            if q[k] and abs(d[k]) > best:
                best = abs(d[k])
        if best == 0.0:
            continue
        last = a
        for k in range(a + 1, b):
            if q[k] and abs(d[k]) == best:
                vert[k] = True
                stack.append((last, k))
                last = k
        stack.append((last, b))


@kernel
def split(
    x: np.ndarray,
    y: np.ndarray,
    threshold: np.ndarray,
    start: np.ndarray,
    end: np.ndarray,
    robust: bool,
    n_min: int,
) -> tuple[np.ndarray, np.ndarray]:
    """Split the segments ``[start, end)`` of at least ``n_min`` points until every one is
    straight; keep the pieces of at least ``n_min`` points.

    The segments are sorted and disjoint. ``threshold`` ``(P,)`` m is the split distance at each
    point. A point is a split vertex when it is the farthest from its piece's chord among points
    beyond their threshold; with ``robust`` only points that have a neighbour beyond the
    threshold on the same side count, so an isolated outlier never splits. The vertex ends one
    piece and starts the next. Returns the pieces' ``(start, end)`` sorted by start.
    """
    n = x.shape[0]
    vert = np.zeros(n, dtype=np.bool_)
    d = np.empty(n)
    q = np.zeros(n, dtype=np.bool_)
    n_out = 0
    for j in range(start.shape[0]):
        s, e = start[j], end[j]
        if e - s < n_min:
            continue
        vert[s] = True
        vert[e - 1] = True
        _split_vertices(x, y, threshold, s, e - 1, robust, vert, d, q)
        for k in range(s, e):
            n_out += vert[k]
    out_s = np.empty(n_out, dtype=np.intp)
    out_e = np.empty(n_out, dtype=np.intp)
    k = 0
    for j in range(start.shape[0]):
        s, e = start[j], end[j]
        if e - s < n_min:
            continue
        last = s
        for i in range(s + 1, e):
            if vert[i]:
                if i + 1 - last >= n_min:
                    out_s[k] = last
                    out_e[k] = i + 1
                    k += 1
                last = i
    return out_s[:k], out_e[:k]
