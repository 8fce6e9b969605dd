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
    i = np.arange(n)
    nxt = np.searchsorted(first, i, side="right")  # lines starting at or before each point
    prev = nxt - 1
    pl = np.where(prev >= 0, last[np.maximum(prev, 0)], -1)
    gap = i > pl  # between the previous line's last inlier and the next line's first
    x, y = pts.all_x, pts.all_y
    tol = eps + eps_per_m * pts.all_r
    # forward: points after line `prev`
    pc = np.maximum(prev, 0)
    fwd = gap & (prev >= 0) & (np.abs(x * fit.cos[pc] + y * fit.sin[pc] - fit.rho[pc]) < tol)
    bad = (~fwd).cumsum()
    base = np.where(prev >= 0, bad[np.maximum(pl, 0)], 0)
    fwd &= bad == base
    # backward: points before line `nxt`
    nc = np.minimum(nxt, n_lines - 1)
    bwd = gap & (nxt < n_lines) & (np.abs(x * fit.cos[nc] + y * fit.sin[nc] - fit.rho[nc]) < tol)
    bad_b = (~bwd)[::-1].cumsum()[::-1]  # misses from each point to the end
    nf = first[nc]
    stop = np.where(nxt < n_lines, bad_b[np.minimum(nf, n - 1)], 0)
    bwd &= bad_b == stop
    both = fwd & bwd
    if both.any():  # a point continuing both neighbours goes to the nearer one
        df = np.abs(x * fit.cos[pc] + y * fit.sin[pc] - fit.rho[pc])
        db = np.abs(x * fit.cos[nc] + y * fit.sin[nc] - fit.rho[nc])
        fwd &= ~both | (df <= db)
        bwd &= ~(both & (df <= db))
    fi = fwd.nonzero()[0]
    bi = bwd.nonzero()[0]
    if fi.shape[0] == 0 and bi.shape[0] == 0:
        return m, first, last, False
    m = m.copy()
    last = last.copy()
    first = first.copy()
    for sel, lab in ((fi, prev[fi]), (bi, nxt[bi])):
        if sel.shape[0] == 0:
            continue
        px, py = x[sel], y[sel]
        m[0] += np.bincount(lab, minlength=n_lines)
        m[1] += np.bincount(lab, px, n_lines)
        m[2] += np.bincount(lab, py, n_lines)
        m[3] += np.bincount(lab, px * px, n_lines)
        m[4] += np.bincount(lab, px * py, n_lines)
        m[5] += np.bincount(lab, py * py, n_lines)
    if fi.shape[0]:
        np.maximum.at(last, prev[fi], fi)
    if bi.shape[0]:
        np.minimum.at(first, nxt[bi], bi)
    return m, first, last, True
