"""Ray casting for evenly spaced beams: each wall is tested only against the beams whose angles
it spans, so the cost grows with the beams the walls cover, not with beams x walls.

Gives the same hits as :func:`fakesensor.scene.raycast.cast_rays` (the same formulas on the same
directions; among equally near walls the lowest index), and is what makes maps of thousands of
wall faces (occupancy grids) cheap enough for 50 scans a second.
"""

from __future__ import annotations

import math

import numpy as np

from .raycast import ray_hits

#: Slack (beams) when deciding which beams a wall's angular span contains.
_EPS_BEAMS = 1e-6


def cast_beams(
    origin: np.ndarray, directions: np.ndarray, angle0: float, increment: float, walls: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Nearest hit of each beam on the walls.

    ``origin`` ``(2,)`` m; ``directions`` ``(N, 2)`` unit vectors, beam ``k`` pointing at the
    world angle ``angle0 + k * increment`` rad (``increment > 0``, ``N * increment < 2 pi``);
    ``walls`` ``(M, 2, 2)`` m. Returns ``(t, idx)``: ``(N,)`` float64 distance (m) to the nearest
    hit (``inf``: none) and ``(N,)`` int64 wall index (-1: none).
    """
    o = np.asarray(origin, dtype=np.float64)
    d = np.asarray(directions, dtype=np.float64)
    walls = np.asarray(walls, dtype=np.float64)
    n, m = d.shape[0], walls.shape[0]
    best_t = np.full(n, np.inf)
    best_i = np.full(n, -1, dtype=np.int64)
    if m == 0 or n == 0:
        return best_t, best_i
    p = walls[:, 0, :]
    e = walls[:, 1, :] - p
    w = p - o
    q = walls[:, 1, :] - o
    a_p = np.arctan2(w[:, 1], w[:, 0])
    a_q = np.arctan2(q[:, 1], q[:, 0])
    span = (a_q - a_p + math.pi) % (2 * math.pi) - math.pi  # signed, (-pi, pi]
    low = np.where(span >= 0, a_p, a_q)
    period = 2 * math.pi / increment  # beams per turn
    f = ((low - angle0) / increment) % period  # beam coordinate of the span's start
    s = np.abs(span) / increment
    seg_parts, beam_parts = [], []
    for shift in (0.0, -period):  # the span, and its part that wraps past beam `period`
        first = np.maximum(np.ceil(f + shift - _EPS_BEAMS), 0).astype(np.int64)
        last = np.minimum(np.floor(f + shift + s + _EPS_BEAMS), n - 1).astype(np.int64)
        count = np.maximum(last - first + 1, 0)
        total = int(count.sum())
        if total == 0:
            continue
        seg = np.repeat(np.arange(m), count)
        starts = np.repeat(np.cumsum(count) - count, count)
        seg_parts.append(seg)
        beam_parts.append(np.repeat(first, count) + (np.arange(total) - starts))
    if not seg_parts:
        return best_t, best_i
    seg = np.concatenate(seg_parts)
    beam = np.concatenate(beam_parts)
    dx, dy = d[beam, 0], d[beam, 1]
    ex, ey = e[seg, 0], e[seg, 1]
    wx, wy = w[seg, 0], w[seg, 1]
    t, hit = ray_hits(dx, dy, ex, ey, wx, wy)  # as in cast_rays, so the hits are the same
    beam, seg, t = beam[hit], seg[hit], t[hit]
    np.minimum.at(best_t, beam, t)
    nearest = t == best_t[beam]
    none = np.int64(m)
    best_i[:] = none
    np.minimum.at(best_i, beam[nearest], seg[nearest])
    best_i[best_i == none] = -1
    return best_t, best_i
