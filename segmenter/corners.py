"""Corner settling: points near a corner go to the line on their side of the intersection.

RANSAC inside a split subset takes every point within ``eps`` of its line, so a subset whose
split vertex landed a few beams past a corner keeps the first points of the next wall. Where two
neighbouring lines meet (they intersect near their facing ends), the bearing of the intersection
divides the points: those beyond it move to the other line when they are its inliers, otherwise
they are dropped.
"""

from __future__ import annotations

import numpy as np

from .fit import Fit
from .points import Points


def settle_corners(
    pts: Points,
    idx: np.ndarray,
    line_of: np.ndarray,
    fit: Fit,
    first: np.ndarray,
    last: np.ndarray,
    eps: np.ndarray,
    *,
    reach: float,
    min_sin: float = 0.25,
) -> tuple[np.ndarray, np.ndarray]:
    """Reassign inliers across the corners of beam-order neighbouring lines.

    ``idx`` ``(T,)`` inlier point indices and ``line_of`` their lines (numbered in beam order),
    ``fit`` their fits, ``first`` / ``last`` ``(L,)`` each line's first / last inlier point,
    ``eps`` ``(P,)`` inlier distance (m). Two neighbours form a corner when the sine of their
    angle exceeds ``min_sin`` and their intersection is within ``reach`` m (plus 2 % of the
    range) of both facing end points. Returns the new ``(idx, line_of)`` (not grouped).
    """
    n_lines = fit.rho.shape[0]
    if n_lines < 2:
        return idx, line_of
    c, s, rho = fit.cos, fit.sin, fit.rho
    det = c[:-1] * s[1:] - s[:-1] * c[1:]
    ok = np.abs(det) > min_sin
    if not np.count_nonzero(ok):
        return idx, line_of
    inv = 1.0 / np.where(ok, det, 1.0)
    cx = (rho[:-1] * s[1:] - rho[1:] * s[:-1]) * inv
    cy = (c[:-1] * rho[1:] - c[1:] * rho[:-1]) * inv
    # both facing end points at once: row 0 the last point of line j, row 1 the first of j + 1
    e = np.empty((2, n_lines - 1), dtype=np.intp)
    e[0] = last[:-1]
    e[1] = first[1:]
    lim = reach + 0.02 * pts.r[e[0]]
    near = np.hypot(cx - pts.x[e], cy - pts.y[e]) < lim
    ok &= near[0]
    ok &= near[1]
    if not np.count_nonzero(ok):
        return idx, line_of
    # bearing of the corner after line j at bnd[j + 1] (before line j at bnd[j]); NaN where
    # there is none, so that no comparison with it holds
    bnd = np.empty(n_lines + 1)
    bnd[0] = np.nan
    bnd[n_lines] = np.nan
    bnd[1:n_lines] = np.where(ok, np.arctan2(cy, cx), np.nan)
    th = pts.theta[idx]
    fwd = th > bnd[1:][line_of]
    back = th < bnd[:-1][line_of]
    moved = fwd | back
    if not np.count_nonzero(moved):
        return idx, line_of
    new = line_of + fwd - back
    mv = moved.nonzero()[0]
    mi = idx[mv]
    far = fit.distance(new[mv], pts.x[mi], pts.y[mi]) >= eps[mi]
    if not np.count_nonzero(far):
        return idx, new
    keep = np.empty(idx.shape[0], dtype=bool)
    keep.fill(True)
    keep[mv[far]] = False
    return idx[keep], new[keep]
