"""RANSAC line search: inside the split subsets (compiled, the hybrid) and over the whole scan
(numpy, the baseline).

A round of :func:`ransac_groups` draws ``m`` point pairs in every open subset, keeps each
subset's best pair when it has at least ``n_min`` inliers, refits it by total least squares,
takes the points within ``eps`` of that fit as the line's inliers and removes them; subsets with
at least ``n_min`` points left go to the next round.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from scanseg.jit import kernel

from .draws import uniforms
from .fit import add_point, fit_row, hypot, moments_of


@kernel
def _count(
    x: np.ndarray, y: np.ndarray, eps: np.ndarray, lo: int, hi: int, nx: float, ny: float, c: float
) -> int:
    """How many of the points ``lo..hi-1`` lie within their ``eps`` of the line ``(nx, ny, c)``."""
    score = 0
    for i in range(lo, hi):
        score += abs(x[i] * nx + y[i] * ny - c) < eps[i]
    return score


@kernel
def ransac_groups(
    x: np.ndarray,
    y: np.ndarray,
    eps: np.ndarray,
    start: np.ndarray,
    end: np.ndarray,
    n_min: int,
    trials: int,
    rounds: int,
    state: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Lines found by RANSAC inside each group of points ``[start[g], end[g])``.

    ``eps`` ``(P,)`` is the inlier distance per point (m); groups may share their end points.
    The pairs come from the stream ``state`` (:func:`~segmenter.draws.uniforms`), which
    advances. Returns ``(inliers, line_of)``: the inlier point indices of all lines, and for each
    the line number (lines numbered in order of discovery; inliers grouped by round, then by
    line, ascending within a line).
    """
    total = 0
    g = 0
    for j in range(start.shape[0]):
        if end[j] - start[j] >= n_min:
            total += end[j] - start[j]
            g += 1
    # the open groups: their points idx[offset[j] : offset[j] + counts[j]]
    idx = np.empty(total, dtype=np.intp)
    offset = np.empty(g, dtype=np.intp)
    counts = np.empty(g, dtype=np.intp)
    k = 0
    j = 0
    for i in range(start.shape[0]):
        if end[i] - start[i] >= n_min:
            offset[j] = k
            counts[j] = end[i] - start[i]
            for p in range(start[i], end[i]):
                idx[k] = p
                k += 1
            j += 1
    # the open groups' points gathered (contiguous: the counting loops vectorise)
    gx = x[idx]
    gy = y[idx]
    ge = eps[idx]
    out_idx = np.empty(total, dtype=np.intp)
    out_line = np.empty(total, dtype=np.intp)
    n_out = 0
    n_lines = 0
    taken = np.zeros(total, dtype=np.bool_)
    m = np.empty(6)
    for _ in range(rounds):
        if g == 0:
            break
        u = uniforms(state, 2 * trials * g)  # as (2, trials, g) in C order
        tg = trials * g
        more = 0
        n_good = 0
        rest = np.empty(g, dtype=np.intp)  # points left per group, 0 when it gave no line
        for j in range(g):
            o = offset[j]
            cnt = counts[j]
            best = -1
            bnx = bny = bc = 0.0
            for t in range(trials):
                i1 = int(u[t * g + j] * cnt)
                i2 = int(u[tg + t * g + j] * (cnt - 1))
                if i2 >= i1:
                    i2 += 1
                ax = gx[o + i1]
                ay = gy[o + i1]
                nx = ay - gy[o + i2]
                ny = gx[o + i2] - ax
                norm = hypot(nx, ny)
                if not norm > 1e-9:
                    score = 0  # a pair of coincident points: no line
                else:
                    inv = 1.0 / norm
                    nx *= inv
                    ny *= inv
                    c = nx * ax + ny * ay
                    score = _count(gx, gy, ge, o, o + cnt, nx, ny, c)
                if score > best:
                    best, bnx, bny, bc = score, nx, ny, c
            rest[j] = 0
            if best < n_min:
                continue
            # total least squares over the best pair's inliers, then the inliers of that fit
            m[:] = 0.0
            for i in range(o, o + cnt):
                if abs(gx[i] * bnx + gy[i] * bny - bc) < ge[i]:
                    add_point(m, gx[i], gy[i], 1.0)
            c, s, rho, _, _, _, _, _ = fit_row(m)
            got = 0
            for i in range(o, o + cnt):
                taken[i] = abs(gx[i] * c + gy[i] * s - rho) < ge[i]
                got += taken[i]
            if got < n_min:
                continue
            for i in range(o, o + cnt):
                if taken[i]:
                    out_idx[n_out] = idx[i]
                    out_line[n_out] = n_lines + n_good
                    n_out += 1
            n_good += 1
            rest[j] = cnt - got
            more += rest[j] >= n_min
        n_lines += n_good
        if n_good == 0 or more == 0:
            break
        # the rest of the groups that gave a line goes on to the next round
        k = 0
        jn = 0
        for j in range(g):
            if rest[j] < n_min:
                continue
            o = offset[j]
            cnt = counts[j]
            offset[jn] = k
            counts[jn] = rest[j]
            for i in range(o, o + cnt):  # k <= i: compacted in place
                if not taken[i]:
                    idx[k] = idx[i]
                    gx[k] = gx[i]
                    gy[k] = gy[i]
                    ge[k] = ge[i]
                    k += 1
            jn += 1
        g = jn
    return out_idx[:n_out], out_line[:n_out]


def sequential_ransac(
    x: np.ndarray,
    y: np.ndarray,
    eps: np.ndarray,
    piece_breaks: Callable[[np.ndarray], np.ndarray],
    *,
    n_min: int,
    trials: int,
    window: int,
    rng: np.random.Generator,
    max_lines: int = 64,
) -> tuple[np.ndarray, np.ndarray]:
    """Sequential RANSAC over all points: the best line, its largest contiguous piece, repeat.

    Pairs are drawn with the second point at most ``window`` points from the first.
    ``piece_breaks(inliers)`` gives ``(len-1,)`` bool breaks between consecutive inlier points.
    Returns ``(inliers, line_of)`` like :func:`ransac_groups`.
    """
    remaining = np.arange(x.shape[0])
    out_idx: list[np.ndarray] = []
    out_line: list[np.ndarray] = []
    while remaining.shape[0] >= n_min and len(out_idx) < max_lines:
        n = remaining.shape[0]
        i1 = rng.integers(0, n, trials)
        off = rng.integers(1, window + 1, trials) * np.where(rng.random(trials) < 0.5, -1, 1)
        i2 = np.clip(i1 + off, 0, n - 1)
        i2 = np.where(i2 == i1, np.where(i1 > 0, i1 - 1, i1 + 1), i2)
        a = remaining[i1]
        b = remaining[i2]
        nx = y[a] - y[b]
        ny = x[b] - x[a]
        norm = np.hypot(nx, ny)
        good = norm > 1e-9
        inv = np.where(good, 1.0 / np.where(good, norm, 1.0), 0.0)
        nx *= inv
        ny *= inv
        c = np.where(good, nx * x[a] + ny * y[a], np.inf)
        px = x[remaining]
        py = y[remaining]
        inl = np.abs(px * nx[:, None] + py * ny[:, None] - c[:, None]) < eps[remaining]
        best = int(np.argmax(inl.sum(axis=1)))
        cand = remaining[inl[best]]
        if cand.shape[0] < n_min:
            break
        # the largest contiguous piece, refitted, and its inliers of the fit
        cut = piece_breaks(cand).nonzero()[0] + 1
        bounds = np.concatenate(([0], cut, [cand.shape[0]]))
        p = int(np.argmax(np.diff(bounds)))
        piece = cand[bounds[p] : bounds[p + 1]]
        if piece.shape[0] < n_min:
            break
        fc, fs, frho = fit_row(moments_of(x, y, piece))[:3]
        lo, hi = piece[0], piece[-1]
        span = remaining[(remaining >= lo) & (remaining <= hi)]
        piece = span[np.abs(x[span] * fc + y[span] * fs - frho) < eps[span]]
        if piece.shape[0] < n_min:
            break
        out_line.append(np.full(piece.shape[0], len(out_idx)))
        out_idx.append(piece)
        remaining = remaining[~np.isin(remaining, piece, assume_unique=True)]
    if not out_idx:
        empty = np.empty(0, dtype=np.intp)
        return empty, empty
    return np.concatenate(out_idx), np.concatenate(out_line)
