"""Line growing: a line takes the valid points that continue it beyond its ends.

Far along a wall seen at grazing incidence the beams hit metres apart, so those points fall out
of every run (they are isolated). Each line is grown, in beam order, over the consecutive valid
points right after its last inlier (and right before its first) that lie within ``eps`` of it;
the first point off the line (an occluder, a spurious return) stops the growth.
"""

from __future__ import annotations

import numpy as np

from .fit import Fit, label_moments
from .points import Points


def extend_lines(
    pts: Points,
    m: np.ndarray,
    first: np.ndarray,
    last: np.ndarray,
    fit: Fit,
    eps: float,
    eps_per_m: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, bool]:
    """Grow lines over the valid points that continue them.

    ``m`` ``(6, L)`` moments of lines sorted by ``first``; ``first`` / ``last`` ``(L,)`` indices of
    their first / last inlier in the *all* valid points of ``pts`` (``pts.all_*``); ``fit`` their
    fits. Returns the new ``(m, first, last)`` (same indexing) and whether anything grew.
    """
    n_lines = m.shape[1]
    n = pts.all_x.shape[0]
    if n_lines == 0 or n == 0:
        return m, first, last, False
    x, y, r = pts.all_x, pts.all_y, pts.all_r
    xi, yi, ri = x.item, y.item, r.item  # the walk is a few points per line: Python floats
    cl, sl, rl = fit.cos.tolist(), fit.sin.tolist(), fit.rho.tolist()
    fl, ll = first.tolist(), last.tolist()
    # forward from each line's last inlier up to the next line's first, backward likewise;
    # grown points ordered by direction, then steps from the end, then line (as the arrays used)
    grown: list[tuple[int, int, int, int, float]] = []  # (direction, step, line, point, dist)
    for j in range(n_lines):
        c, s_, rho = cl[j], sl[j], rl[j]
        stop = fl[j + 1] if j + 1 < n_lines else n
        p = ll[j] + 1
        t = 0
        while p < stop:
            d = abs(xi(p) * c + yi(p) * s_ - rho)
            if not d < eps + eps_per_m * ri(p):
                break
            grown.append((0, t, j, p, d))
            p += 1
            t += 1
        stop = ll[j - 1] if j > 0 else -1
        p = fl[j] - 1
        t = 0
        while p > stop:
            d = abs(xi(p) * c + yi(p) * s_ - rho)
            if not d < eps + eps_per_m * ri(p):
                break
            grown.append((1, t, j, p, d))
            p -= 1
            t += 1
    if not grown:
        return m, first, last, False
    grown.sort()
    gl = np.array([g[2] for g in grown], dtype=np.intp)
    gp = np.array([g[3] for g in grown], dtype=np.intp)
    if gp.shape[0] > 1:  # a point continuing both neighbours goes to the nearer one
        gd = np.array([g[4] for g in grown])
        o = np.lexsort((gd, gp))
        keep = np.empty(gp.shape[0], dtype=bool)
        keep.fill(True)
        keep[o[1:][gp[o][1:] == gp[o][:-1]]] = False
        gl, gp = gl[keep], gp[keep]
    m = m + label_moments(x, y, gp, gl, n_lines, ends=False)[0]
    last = last.copy()
    first = first.copy()
    np.maximum.at(last, gl, gp)
    np.minimum.at(first, gl, gp)
    return m, first, last, True
