"""Line growing: a line takes the valid points that continue it beyond its ends.

Far along a wall seen at grazing incidence the beams hit metres apart, so those points fall out
of every run (they are isolated). Each line is grown, in beam order, over the consecutive valid
points right after its last inlier (and right before its first) that lie within ``eps`` of it;
the first point beyond the line stops the growth; a few points in front of it (spurious returns)
are looked past. (Compiled kernel piece.)
"""

from __future__ import annotations

import numpy as np

from scanseg.jit import kernel

from .fit import add_point


@kernel
def extend_lines(
    x: np.ndarray,
    y: np.ndarray,
    r: np.ndarray,
    m: np.ndarray,
    first: np.ndarray,
    last: np.ndarray,
    fit: np.ndarray,
    eps: float,
    eps_per_m: float,
    skip: int,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, bool]:
    """Grow lines over the valid points ``x``, ``y``, ``r`` ``(A,)`` that continue them.

    Growth goes on past up to ``skip`` consecutive points in front of the line (spurious returns
    between a grazing wall's sparse far points) when a point after them continues it; it stops
    at the first point beyond the line (the scan sees past the wall's end) or at the next line.

    ``m`` ``(L, 6)`` moments of lines sorted by ``first``; ``first`` / ``last`` ``(L,)`` indices
    of their first / last inlier among the valid points; ``fit`` ``(L, 3)`` their ``(cos, sin,
    rho)``. A point that continues two lines goes to the nearer one (the first, in the order
    direction (forward, backward), steps from the end, line, of equally near ones). Returns the
    new ``(m, first, last)`` and whether anything grew.
    """
    n_lines = m.shape[0]
    n = x.shape[0]
    if n_lines == 0 or n == 0:
        return m, first, last, False
    # the grown points: (direction, step, line) as one sort key, the line, the point, distance
    cap = 2 * n + 2
    key = np.empty(cap, dtype=np.int64)
    line = np.empty(cap, dtype=np.intp)
    point = np.empty(cap, dtype=np.intp)
    dist = np.empty(cap)
    k = 0
    for j in range(n_lines):
        c, s, rho = fit[j, 0], fit[j, 1], fit[j, 2]
        # forward from the line's last inlier up to the next line's first, backward likewise
        for d in range(2):
            if d == 0:
                p, stop, step = last[j] + 1, first[j + 1] if j + 1 < n_lines else n, 1
            else:
                p, stop, step = first[j] - 1, last[j - 1] if j > 0 else -1, -1
            t = 0
            skipped = 0
            while (p - stop) * step < 0:
                off = x[p] * c + y[p] * s - rho  # > 0: beyond the line
                if abs(off) < eps + eps_per_m * r[p]:
                    key[k] = (d * (n + 1) + t) * n_lines + j
                    line[k] = j
                    point[k] = p
                    dist[k] = abs(off)
                    k += 1
                    skipped = 0
                elif off < 0.0 and skipped < skip:
                    skipped += 1  # a return in front of the wall (spurious): look past it
                else:
                    break
                p += step
                t += 1
    if k == 0:
        return m, first, last, False
    order = np.argsort(key[:k])
    # the nearest distance per point, then each point to the first line at that distance;
    # summed per line from zero (delta), in that order
    best = np.full(n, np.inf)
    for i in order:
        best[point[i]] = min(best[point[i]], dist[i])
    taken = np.zeros(n, dtype=np.bool_)
    delta = np.zeros((n_lines, 6))
    fl = first.copy()
    ll = last.copy()
    for i in order:
        p = point[i]
        j = line[i]
        if dist[i] == best[p] and not taken[p]:
            taken[p] = True
            add_point(delta[j], x[p], y[p], 1.0)
            if p > ll[j]:
                ll[j] = p
            elif p < fl[j]:
                fl[j] = p
    return m + delta, fl, ll, True
