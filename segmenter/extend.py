"""Line growing: a line takes the valid points that continue it beyond its ends.

Far along a wall seen at grazing incidence the beams hit metres apart, so those points fall out
of every run (they are isolated). Each line is grown, in beam order, over the consecutive valid
points right after its last inlier (and right before its first) that lie within ``eps`` of it;
the first point off the line (an occluder, a spurious return) stops the growth.
"""

from __future__ import annotations

import numpy as np

from .fit import Fit
from .points import Points


def extend_lines(
    pts: Points,
    m: np.ndarray,
    first: np.ndarray,
    last: np.ndarray,
    fit: Fit,
    eps: float,
    eps_per_m: float,
    skip: int = 0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, bool]:
    """Grow lines over the valid points that continue them.

    Growth goes on past up to ``skip`` consecutive points in front of the line (spurious returns
    between a grazing wall's sparse far points) when a point after them continues it; it stops at
    the first point beyond the line (the scan sees past the wall's end) or at the next line.

    ``m`` ``(6, L)`` moments of lines sorted by ``first``; ``first`` / ``last`` ``(L,)`` indices of
    their first / last inlier in the *all* valid points of ``pts`` (``pts.all_*``); ``fit`` their
    fits. Returns the new ``(m, first, last)`` (same indexing) and whether anything grew.
    """
    n_lines = m.shape[1]
    n = pts.all_x.shape[0]
    if n_lines == 0 or n == 0:
        return m, first, last, False
    xi, yi, ri = pts.all_x.item, pts.all_y.item, pts.all_r.item  # a few points per line
    cl, sl, rl = fit.cos.tolist(), fit.sin.tolist(), fit.rho.tolist()
    fl, ll = first.tolist(), last.tolist()
    # forward from each line's last inlier up to the next line's first, backward likewise
    grown: list[tuple[int, int, int, int, float, float, float]] = []
    for j in range(n_lines):  # (direction, step, line, point, dist, x, y)
        c, s_, rho = cl[j], sl[j], rl[j]
        for direction, p, stop, step in (
            (0, ll[j] + 1, fl[j + 1] if j + 1 < n_lines else n, 1),
            (1, fl[j] - 1, ll[j - 1] if j > 0 else -1, -1),
        ):
            t = 0
            skipped = 0
            while (p - stop) * step < 0:
                px, py = xi(p), yi(p)
                off = px * c + py * s_ - rho  # > 0: beyond the line
                d = abs(off)
                if d < eps + eps_per_m * ri(p):
                    grown.append((direction, t, j, p, d, px, py))
                    skipped = 0
                elif off < 0.0 and skipped < skip:
                    skipped += 1  # a return in front of the wall (spurious): look past it
                else:
                    break
                p += step
                t += 1
    if not grown:
        return m, first, last, False
    # summed in the order direction, steps from the end, line; (direction, step, line) is unique
    grown.sort()
    # a point continuing two lines goes to the nearer one (the first of equally near ones)
    best: dict[int, tuple[float, int]] = {}
    for k, g in enumerate(grown):
        b = best.get(g[3])
        if b is None or g[4] < b[0]:
            best[g[3]] = (g[4], k)
    # the grown points' moments, each line's summed in that order from zero (as np.bincount)
    delta = [[0.0] * n_lines for _ in range(6)]
    d0, d1, d2, d3, d4, d5 = delta
    for k, (_, _, j, p, _, px, py) in enumerate(grown):
        if best[p][1] != k:
            continue
        d0[j] += 1.0
        d1[j] += px
        d2[j] += py
        d3[j] += px * px
        d4[j] += px * py
        d5[j] += py * py
        if p > ll[j]:
            ll[j] = p
        elif p < fl[j]:
            fl[j] = p
    m = m + np.array(delta)
    return m, np.array(fl, dtype=np.intp), np.array(ll, dtype=np.intp), True
