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
    # the points outside every line's span, in runs between consecutive lines
    mark = np.zeros(n + 1, dtype=np.intp)
    np.add.at(mark, first, 1)
    np.add.at(mark, last + 1, -1)
    gi = (mark[:-1].cumsum() == 0).nonzero()[0]
    if gi.shape[0] == 0:
        return m, first, last, False
    nxt = np.searchsorted(first, gi)  # the line after each gap point
    prev = nxt - 1  # and the one before
    x, y = pts.all_x[gi], pts.all_y[gi]
    tol = eps + eps_per_m * pts.all_r[gi]
    pc = np.maximum(prev, 0)
    nc = np.minimum(nxt, n_lines - 1)
    df = np.abs(x * fit.cos[pc] + y * fit.sin[pc] - fit.rho[pc])
    db = np.abs(x * fit.cos[nc] + y * fit.sin[nc] - fit.rho[nc])
    # consecutive on-line points right after `prev` (forward) and right before `nxt` (backward);
    # a gap point's neighbour in gi belongs to the same gap when it is the next valid point
    new_gap = np.ones(gi.shape[0], dtype=bool)
    new_gap[1:] = nxt[1:] != nxt[:-1]
    miss = ~((prev >= 0) & (df < tol))
    cm = miss.cumsum()
    start_pos = np.maximum.accumulate(np.where(new_gap, np.arange(gi.shape[0]), 0))
    fwd = (cm - cm[start_pos] + miss[start_pos]) == 0
    fwd &= gi[start_pos] == np.where(prev >= 0, last[pc] + 1, 0)  # the gap starts at the line
    miss_b = ~((nxt < n_lines) & (db < tol))
    cb = miss_b[::-1].cumsum()[::-1]
    end_gap = np.ones(gi.shape[0], dtype=bool)
    end_gap[:-1] = new_gap[1:]
    end_pos = np.minimum.accumulate(np.where(end_gap, np.arange(gi.shape[0]), gi.shape[0])[::-1])[
        ::-1
    ]
    bwd = (cb - cb[end_pos] + miss_b[end_pos]) == 0
    bwd &= gi[end_pos] == np.where(nxt < n_lines, first[nc] - 1, n - 1)  # ends at the line
    both = fwd & bwd
    if both.any():  # a point continuing both neighbours goes to the nearer one
        near_f = df <= db
        fwd &= ~both | near_f
        bwd &= ~both | ~near_f
    fi = fwd.nonzero()[0]
    bi = bwd.nonzero()[0]
    pl, nl = prev[fi], nxt[bi]
    fi, bi = gi[fi], gi[bi]
    if fi.shape[0] == 0 and bi.shape[0] == 0:
        return m, first, last, False
    m = m.copy()
    last = last.copy()
    first = first.copy()
    x, y = pts.all_x, pts.all_y
    for sel, lab in ((fi, pl), (bi, nl)):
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
        np.maximum.at(last, pl, fi)
    if bi.shape[0]:
        np.minimum.at(first, nl, bi)
    return m, first, last, True
