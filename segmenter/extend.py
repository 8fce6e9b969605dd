"""Line growing: a line takes the valid points that continue it beyond its ends.

Far along a wall seen at grazing incidence the beams hit metres apart, so those points fall out
of every run (they are isolated). Each line is grown, in beam order, over the consecutive valid
points right after its last inlier (and right before its first) that lie within ``eps`` of it;
the first point off the line (an occluder, a spurious return) stops the growth. (Compiled
kernel piece.)
"""

from __future__ import annotations

import numpy as np

from .fit import add_point
from .jit import kernel


@kernel
def _reach(
    x: np.ndarray,
    y: np.ndarray,
    r: np.ndarray,
    fit: np.ndarray,
    j: int,
    p: int,
    stop: int,
    step: int,
    eps: float,
    eps_per_m: float,
) -> int:
    """How many consecutive points from ``p`` on (by ``step``, before ``stop``) continue line
    ``j`` of ``fit`` ``(L, 3)``."""
    c, s, rho = fit[j, 0], fit[j, 1], fit[j, 2]
    t = 0
    while p != stop and abs(x[p] * c + y[p] * s - rho) < eps + eps_per_m * r[p]:
        p += step
        t += 1
    return t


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
) -> tuple[np.ndarray, np.ndarray, np.ndarray, bool]:
    """Grow lines over the valid points ``x``, ``y``, ``r`` ``(A,)`` that continue them.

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
    # forward from each line's last inlier up to the next line's first, backward likewise
    grow = np.zeros((2, n_lines), dtype=np.intp)
    for j in range(n_lines):
        stop = first[j + 1] if j + 1 < n_lines else n
        grow[0, j] = _reach(x, y, r, fit, j, last[j] + 1, stop, 1, eps, eps_per_m)
        stop = last[j - 1] if j > 0 else -1
        grow[1, j] = _reach(x, y, r, fit, j, first[j] - 1, stop, -1, eps, eps_per_m)
    longest = grow.max()
    if longest == 0:
        return m, first, last, False
    # two walks over the grown points in that order: the nearest distance per point, then
    # each point to the first line at that distance; summed per line from zero (delta)
    best = np.full(n, np.inf)
    taken = np.zeros(n, dtype=np.bool_)
    delta = np.zeros((n_lines, 6))
    fl = first.copy()
    ll = last.copy()
    for claim in (False, True):
        for d in range(2):
            for t in range(longest):
                for j in range(n_lines):
                    if t >= grow[d, j]:
                        continue
                    p = last[j] + 1 + t if d == 0 else first[j] - 1 - t
                    dist = abs(x[p] * fit[j, 0] + y[p] * fit[j, 1] - fit[j, 2])
                    if not claim:
                        best[p] = min(best[p], dist)
                    elif dist == best[p] and not taken[p]:
                        taken[p] = True
                        add_point(delta[j], x[p], y[p], 1.0)
                        if p > ll[j]:
                            ll[j] = p
                        elif p < fl[j]:
                            fl[j] = p
    return m + delta, fl, ll, True
