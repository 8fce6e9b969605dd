"""RANSAC line search, vectorised: all hypotheses of all subsets scored as one array operation.

A round draws ``m`` point pairs in every open subset, scores the ``(m, P)`` point-to-hypothesis
distances at once, keeps each subset's best pair when it has at least ``n_min`` inliers, refits
it by total least squares, takes the points within ``eps`` of that fit as the line's inliers and
removes them; subsets with at least ``n_min`` points left go to the next round.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from .draws import uniforms
from .fit import Fit, label_moments, moments


def _relabel(label: np.ndarray, keep_group: np.ndarray) -> np.ndarray:
    new = keep_group.cumsum() - 1
    return new[label]


def ransac_groups(
    x: np.ndarray,
    y: np.ndarray,
    eps: np.ndarray,
    idx: np.ndarray,
    label: np.ndarray,
    offset: np.ndarray,
    counts: np.ndarray,
    *,
    n_min: int,
    trials: int,
    rounds: int,
    state: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Lines found by RANSAC inside each group of points.

    ``idx`` ``(T,)`` are point indices grouped by ``label`` ``(T,)`` (sorted, ``0..G-1``, every
    group non-empty); group ``g`` is ``idx[offset[g] : offset[g] + counts[g]]`` (``offset``,
    ``counts`` ``(G,)`` int). ``eps`` ``(P,)`` is the inlier distance per point (m). The pairs
    come from the stream ``state`` (:func:`~segmenter.draws.uniforms`), which advances.
    Returns ``(inliers, line_of)``: the inlier point indices of all lines, and for each the line
    number (lines numbered in order of discovery; inliers grouped by round, not by line). With
    ``idx`` ascending and a single round (the usual case), inliers are ascending and the lines
    numbered in beam order.
    """
    out_idx: list[np.ndarray] = []
    out_line: list[np.ndarray] = []
    n_lines = 0
    ok = counts >= n_min
    if np.count_nonzero(ok) != ok.shape[0]:
        m = ok[label]
        idx, label = idx[m], _relabel(label[m], ok)
        counts = counts[ok]
        offset = counts.cumsum() - counts
    for _ in range(rounds):
        g = counts.shape[0]
        if g == 0:
            break
        u = uniforms(state, 2 * trials * g).reshape(2, trials, g)
        span = np.empty((2, 1, g))
        span[0, 0] = counts
        np.subtract(counts, 1, out=span[1, 0])
        u *= span
        i12 = u.astype(np.intp)
        i1, i2 = i12[0], i12[1]
        i2 += i2 >= i1
        i12 += offset
        ab = idx[i12]
        a, b = ab[0], ab[1]
        ax = x[a]
        ay = y[a]
        # hypotheses (trials, g): unit normal (nx, ny) and offset c, stacked to repeat at once
        h = np.empty((3, trials, g))
        nx, ny, c = h[0], h[1], h[2]
        np.subtract(ay, y[b], out=nx)
        np.subtract(x[b], ax, out=ny)
        norm = np.hypot(nx, ny)
        good = norm > 1e-9
        degenerate = np.count_nonzero(good) != good.size  # a pair of coincident points
        inv = 1.0 / (np.where(good, norm, 1.0) if degenerate else norm)
        nx *= inv
        ny *= inv
        np.multiply(nx, ax, out=c)
        c += ny * ay
        if degenerate:
            c[~good] = np.inf
        px = x[idx]
        py = y[idx]
        ep = eps[idx]
        hr = h.repeat(counts, axis=2)
        dist = px * hr[0]
        dist += py * hr[1]
        dist -= hr[2]
        inl = np.abs(dist, out=dist) < ep
        score = np.add.reduceat(inl, offset, axis=1, dtype=np.intp)
        best = score.argmax(axis=0)
        accept = score[best, np.arange(g)] >= n_min
        n_acc = np.count_nonzero(accept)
        if not n_acc:
            break
        take = inl[best.repeat(counts), np.arange(idx.shape[0])]
        acc = None if n_acc == g else accept.repeat(counts)
        if acc is not None:
            take &= acc
        # total least squares over the hypothesis' inliers, then the inliers of that fit
        ti = take.nonzero()[0]
        fit = Fit(label_moments(px, py, ti, label[ti], g, ends=False)[0])
        take = fit.distance(label, px, py) < ep
        if acc is not None:
            take &= acc
        ti = take.nonzero()[0]
        tl = label[ti]
        tcount = np.bincount(tl, minlength=g)
        good_line = tcount >= n_min  # (a group not accepted has no inliers)
        n_good = np.count_nonzero(good_line)
        if not n_good:
            break
        if n_good == g:
            out_line.append(tl + n_lines if n_lines else tl)
        else:
            take &= good_line[label]
            ti = take.nonzero()[0]
            tl = label[ti]
            out_line.append((good_line.cumsum() - 1 + n_lines)[tl])
        out_idx.append(idx[ti])
        n_lines += n_good
        # the rest of the groups that gave a line goes on to the next round
        rcount = counts - tcount
        if n_good != g:
            rcount *= good_line
        more = rcount >= n_min
        if not np.count_nonzero(more):
            break
        keep = ~take
        if n_good != g:
            keep &= good_line[label]
        keep &= more[label]
        idx = idx[keep]
        label = _relabel(label[keep], more)
        counts = rcount[more]
        offset = counts.cumsum() - counts
    if len(out_idx) == 1:
        return out_idx[0], out_line[0]
    if not out_idx:
        empty = np.empty(0, dtype=np.intp)
        return empty, empty
    return np.concatenate(out_idx), np.concatenate(out_line)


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
        fit = Fit(moments(x, y, piece, np.zeros(1, dtype=np.intp)))
        lo, hi = piece[0], piece[-1]
        span = remaining[(remaining >= lo) & (remaining <= hi)]
        zero = np.zeros(span.shape[0], dtype=np.intp)
        piece = span[fit.distance(zero, x[span], y[span]) < eps[span]]
        if piece.shape[0] < n_min:
            break
        out_line.append(np.full(piece.shape[0], len(out_idx)))
        out_idx.append(piece)
        remaining = remaining[~np.isin(remaining, piece, assume_unique=True)]
    if not out_idx:
        empty = np.empty(0, dtype=np.intp)
        return empty, empty
    return np.concatenate(out_idx), np.concatenate(out_line)
