"""Explained lines: a final line whose points the other lines already explain is dropped.

Where two surfaces meet at a shallow angle or a wall steps back a few centimetres, RANSAC in
one split subset can draw a third line across the place: its points are the end of one
surface's points and the start of the other's, all within ``eps`` of those surfaces' lines
too, since the three differ by a few degrees there. It shares beams with both neighbours (the
"overlapping lines" of issue 19) and matches no surface. A line is such a bridge or duplicate
when points within ``eps + eps_per_m * r`` m of it and of another output line (between that
line's first and last inlier) number at least ``share`` of its inliers, and what is left could
not be a line of its own (fewer than ``n_min``). Lines are judged fewest inliers first, and a
dropped line explains nothing. A true wall ending in a corner keeps its body: only its few
corner points lie near the other wall. (Compiled kernel piece.)
"""

from __future__ import annotations

import numpy as np

from scanseg.jit import kernel


@kernel
def explained(
    rows: np.ndarray,
    n: np.ndarray,
    ends: np.ndarray,
    x: np.ndarray,
    y: np.ndarray,
    r: np.ndarray,
    eps: float,
    eps_per_m: float,
    share: float,
    n_min: float,
) -> np.ndarray:
    """Which of the ``K`` lines (:func:`~segmenter.kernel.line_rows`' float ``rows``, inliers
    ``n`` ``(K,)``, ``ends`` ``(K, 2)`` first / last inlier index into the valid points ``x``,
    ``y``, ``r`` ``(A,)``) the others explain (module docstring): ``(K,)`` bool, True: drop."""
    k_lines = n.shape[0]
    rho, c, s = rows[:, 4], np.cos(rows[:, 5]), np.sin(rows[:, 5])
    first, last = ends[:, 0], ends[:, 1]
    drop = np.zeros(k_lines, dtype=np.bool_)
    if share <= 0.0 or k_lines < 2:
        return drop
    others = np.empty(k_lines, dtype=np.intp)
    for a in np.argsort(n, kind="mergesort"):
        # the lines sharing points with a, and the stretch of a they share
        n_other = 0
        lo = last[a] + 1
        hi = first[a] - 1
        for b in range(k_lines):
            if b != a and not drop[b] and first[b] <= last[a] and first[a] <= last[b]:
                others[n_other] = b
                n_other += 1
                lo = min(lo, max(first[a], first[b]))
                hi = max(hi, min(last[a], last[b]))
        if hi - lo + 1 < share * n[a]:
            continue  # too little shared to explain it (a corner's point or two; none)
        told = 0
        for p in range(lo, hi + 1):
            tol = eps + eps_per_m * r[p]
            if abs(x[p] * c[a] + y[p] * s[a] - rho[a]) > tol:
                continue
            for q in range(n_other):
                b = others[q]
                if first[b] <= p <= last[b] and abs(x[p] * c[b] + y[p] * s[b] - rho[b]) <= tol:
                    told += 1
                    break
        if told >= share * n[a] and n[a] - told < n_min:
            drop[a] = True
    return drop
