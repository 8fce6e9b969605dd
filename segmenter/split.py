"""Recursive split of runs at the point farthest from the chord, all segments at once.

Each pass handles every still-open segment with a few array operations (no per-point Python):
signed distances of all their points to their chords, the farthest qualifying point per segment
(``np.maximum.reduceat``), and the two halves that share that vertex.
"""

from __future__ import annotations

import numpy as np


def concat_ranges(start: np.ndarray, end: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Indices of ``[start[k], end[k])`` for all k, concatenated.

    Returns ``(idx, label, offset)``: ``idx`` ``(T,)`` the point indices, ``label`` ``(T,)`` the
    segment ``k`` of each, ``offset`` ``(K,)`` where segment ``k`` begins in ``idx``.
    Every segment must be non-empty.
    """
    lens = end - start
    offset = np.cumsum(lens) - lens
    k = np.arange(lens.shape[0])
    label = np.repeat(k, lens)
    idx = np.arange(label.shape[0]) + np.repeat(start - offset, lens)
    return idx, label, offset


def split(
    x: np.ndarray,
    y: np.ndarray,
    threshold: np.ndarray,
    start: np.ndarray,
    end: np.ndarray,
    *,
    robust: bool,
) -> tuple[np.ndarray, np.ndarray]:
    """Split segments ``[start, end)`` of the points ``(x, y)`` until every one is straight.

    ``threshold`` ``(P,)`` m is the split distance at each point. A point is a split vertex when
    it is the farthest from its segment's chord among points beyond their threshold; with
    ``robust`` only points that have a neighbour beyond the threshold on the same side count, so
    an isolated outlier never splits. The vertex ends one half and starts the other.
    Returns the final ``(start, end)`` sorted by start.
    """
    done_s: list[np.ndarray] = []
    done_e: list[np.ndarray] = []
    s = np.asarray(start)
    e = np.asarray(end)
    while s.shape[0]:
        short = (e - s) < 3
        if short.any():
            done_s.append(s[short])
            done_e.append(e[short])
            s = s[~short]
            e = e[~short]
            if not s.shape[0]:
                break
        idx, lab, ofs = concat_ranges(s, e)
        xs = x[s]
        ys = y[s]
        nx = ys - y[e - 1]
        ny = x[e - 1] - xs
        inv = 1.0 / np.maximum(np.hypot(nx, ny), 1e-12)
        nx *= inv
        ny *= inv
        d = (x[idx] - xs[lab]) * nx[lab] + (y[idx] - ys[lab]) * ny[lab]
        ad = np.abs(d)
        over = ad > threshold[idx]
        if robust:
            pos = over & (d > 0)
            neg = over & (d < 0)
            pair = ((pos[1:] & pos[:-1]) | (neg[1:] & neg[:-1])) & (lab[1:] == lab[:-1])
            q = np.zeros_like(over)
            q[1:] = pair
            q[:-1] |= pair
        else:
            q = over
        score = np.where(q, ad, 0.0)
        smax = np.maximum.reduceat(score, ofs)
        go = smax > 0.0
        if not go.all():
            done_s.append(s[~go])
            done_e.append(e[~go])
            if not go.any():
                break
        cand = np.flatnonzero(q & (score == smax[lab]))
        cl = lab[cand]
        first = np.ones(cand.shape[0], dtype=bool)
        first[1:] = cl[1:] != cl[:-1]
        v = idx[cand[first]]
        k = cl[first]
        s = np.concatenate((s[k], v))
        e = np.concatenate((v + 1, e[k]))
    if not done_s:
        empty = np.empty(0, dtype=np.intp)
        return empty, empty
    fs = np.concatenate(done_s)
    fe = np.concatenate(done_e)
    order = np.argsort(fs, kind="stable")
    return fs[order], fe[order]
