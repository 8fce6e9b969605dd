"""Corner settling: points near a corner go to the line on their side of the intersection.

RANSAC inside a split subset takes every point within ``eps`` of its line, so a subset whose
split vertex landed a few beams past a corner keeps the first points of the next wall. Where two
neighbouring lines meet (they intersect near their facing ends), the bearing of the intersection
divides the points: those beyond it move to the other line when they are its inliers, otherwise
they are dropped. (Compiled kernel piece.)
"""

from __future__ import annotations

import math

import numpy as np

from scanseg.jit import kernel

from .fit import hypot


@kernel
def settle_corners(
    x: np.ndarray,
    y: np.ndarray,
    r: np.ndarray,
    theta: np.ndarray,
    idx: np.ndarray,
    line_of: np.ndarray,
    fit: np.ndarray,
    first: np.ndarray,
    last: np.ndarray,
    eps: np.ndarray,
    reach: float,
    min_sin: float = 0.25,
) -> tuple[np.ndarray, np.ndarray]:
    """Reassign inliers across the corners of beam-order neighbouring lines.

    Points ``x``, ``y``, ``r``, ``theta`` ``(P,)``; ``idx`` ``(T,)`` inlier point indices and
    ``line_of`` their lines (numbered in beam order), ``fit`` ``(L, 3)`` the lines' ``(cos, sin,
    rho)``, ``first`` / ``last`` ``(L,)`` each line's first / last inlier point, ``eps`` ``(P,)``
    inlier distance (m). Two neighbours form a corner when the sine of their angle exceeds
    ``min_sin`` and their intersection is within ``reach`` m (plus 2 % of the range) of both
    facing end points. Returns the new ``(idx, line_of)`` (order kept).
    """
    n_lines = fit.shape[0]
    if n_lines < 2:
        return idx, line_of
    # bearing of the corner after line j at bnd[j + 1] (before line j at bnd[j]); NaN where
    # there is none, so that no comparison with it holds
    bnd = np.full(n_lines + 1, np.nan)
    any_corner = False
    for j in range(n_lines - 1):
        c0, s0, r0 = fit[j, 0], fit[j, 1], fit[j, 2]
        c1, s1, r1 = fit[j + 1, 0], fit[j + 1, 1], fit[j + 1, 2]
        det = c0 * s1 - s0 * c1
        if not abs(det) > min_sin:
            continue
        inv = 1.0 / det
        cx = (r0 * s1 - r1 * s0) * inv
        cy = (c0 * r1 - c1 * r0) * inv
        e0 = last[j]
        e1 = first[j + 1]
        lim = reach + 0.02 * r[e0]
        if hypot(cx - x[e0], cy - y[e0]) < lim and hypot(cx - x[e1], cy - y[e1]) < lim:
            bnd[j + 1] = math.atan2(cy, cx)
            any_corner = True
    if not any_corner:
        return idx, line_of
    keep = np.empty(idx.shape[0], dtype=np.bool_)
    new = np.empty_like(line_of)
    n_keep = 0
    for k in range(idx.shape[0]):
        p = idx[k]
        j = line_of[k]
        th = theta[p]
        fwd = th > bnd[j + 1]
        back = th < bnd[j]
        nj = j + fwd - back
        new[k] = nj
        keep[k] = True
        if fwd or back:
            keep[k] = not abs(x[p] * fit[nj, 0] + y[p] * fit[nj, 1] - fit[nj, 2]) >= eps[p]
        n_keep += keep[k]
    if n_keep == idx.shape[0]:
        return idx, new
    return idx[keep], new[keep]
