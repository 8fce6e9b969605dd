"""Recursive split of runs at the point farthest from the chord (compiled kernel piece)."""

from __future__ import annotations

import numpy as np

from scanseg.jit import kernel

from .fit import hypot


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
    stack: np.ndarray,
) -> None:
    """Mark in ``vert`` the split vertices of the edge from point ``a`` to point ``b``.

    The points strictly between are measured against the chord ``a -> b``; those beyond their
    ``threshold`` qualify (with ``robust``, only when a neighbour on the same side does too);
    the farthest qualifying one (every one at that distance) is a vertex, and the pieces between
    the vertices are split in turn. ``d``, ``q`` (as long as ``x``) and ``stack`` (``(2 *
    len(x) + 2,)`` int) are scratch space.
    """
    stack[0] = a
    stack[1] = b
    top = 2
    while top:
        top -= 2
        a = stack[top]
        b = stack[top + 1]
        if b - a < 2:
            continue
        xa, ya = x[a], y[a]
        h0 = x[b] - xa
        h1 = y[b] - ya
        inv = 1.0 / max(hypot(h1, h0), 1e-12)
        h0 *= inv
        h1 *= inv
        h2 = ya * h0 - xa * h1
        # one pass: the distances, whether each point qualifies, the farthest that does
        best = 0.0
        dk = h0 * y[a + 1] - h1 * x[a + 1] - h2
        d[a + 1] = dk
        dn = 0.0
        pair = False  # points k - 1 and k beyond their thresholds on one side
        for k in range(a + 1, b):
            if k + 1 < b:
                dn = h0 * y[k + 1] - h1 * x[k + 1] - h2
                d[k + 1] = dn
            if robust:
                nxt = False
                if k + 1 < b:
                    t0 = threshold[k]
                    t1 = threshold[k + 1]
                    nxt = (dk > t0 and dn > t1) or (dk < -t0 and dn < -t1)
                q[k] = pair or nxt
                pair = nxt
            else:
                q[k] = abs(dk) > threshold[k]
            if q[k] and abs(dk) > best:
                best = abs(dk)
            dk = dn
        if best == 0.0:
            continue
        last = a
        for k in range(a + 1, b):
            if q[k] and abs(d[k]) == best:
                vert[k] = True
                stack[top] = last
                stack[top + 1] = k
                top += 2
                last = k
        stack[top] = last
        stack[top + 1] = b
        top += 2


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
    q = np.empty(n, dtype=np.bool_)
    stack = np.empty(2 * n + 2, dtype=np.intp)
    n_out = 0
    for j in range(start.shape[0]):
        s, e = start[j], end[j]
        if e - s < n_min:
            continue
        vert[s] = True
        vert[e - 1] = True
        _split_vertices(x, y, threshold, s, e - 1, robust, vert, d, q, stack)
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
