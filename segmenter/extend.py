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
    c, s, rho = fit.cos, fit.sin, fit.rho
    lines = np.arange(n_lines)
    # forward from each line's last inlier up to the next line's first, backward likewise
    upper = np.empty(n_lines, dtype=np.intp)
    upper[:-1] = first[1:]
    upper[-1] = n
    lower = np.empty(n_lines, dtype=np.intp)
    lower[1:] = last[:-1]
    lower[0] = -1
    grown: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []  # (line, point, distance)
    for step, cur, stop in ((1, last + 1, upper), (-1, first - 1, lower)):
        act = (cur < stop) if step > 0 else (cur > stop)
        j = lines[act]
        p = cur[act]
        lim = stop[act]
        while j.shape[0]:
            d = np.abs(x[p] * c[j] + y[p] * s[j] - rho[j])
            on = d < eps + eps_per_m * r[p]
            if not np.count_nonzero(on):
                break
            j, p, lim = j[on], p[on], lim[on]
            grown.append((j, p, d[on]))
            p = p + step
            more = (p < lim) if step > 0 else (p > lim)
            j, p, lim = j[more], p[more], lim[more]
    if not grown:
        return m, first, last, False
    gl = np.concatenate([g[0] for g in grown])
    gp = np.concatenate([g[1] for g in grown])
    if gp.shape[0] > 1:  # a point continuing both neighbours goes to the nearer one
        gd = np.concatenate([g[2] for g in grown])
        o = np.lexsort((gd, gp))
        keep = np.empty(gp.shape[0], dtype=bool)
        keep.fill(True)
        keep[o[1:][gp[o][1:] == gp[o][:-1]]] = False
        gl, gp = gl[keep], gp[keep]
    px, py = x[gp], y[gp]
    m = m.copy()
    m[0] += np.bincount(gl, minlength=n_lines)
    m[1] += np.bincount(gl, px, n_lines)
    m[2] += np.bincount(gl, py, n_lines)
    m[3] += np.bincount(gl, px * px, n_lines)
    m[4] += np.bincount(gl, px * py, n_lines)
    m[5] += np.bincount(gl, py * py, n_lines)
    last = last.copy()
    first = first.copy()
    np.maximum.at(last, gl, gp)
    np.minimum.at(first, gl, gp)
    return m, first, last, True
