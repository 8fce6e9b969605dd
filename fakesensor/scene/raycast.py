"""Vectorised ray casting: every beam against every wall as numpy matrix operations."""

from __future__ import annotations

import numpy as np

#: Largest (rays x walls) block computed at once; bigger maps are cast in blocks of walls.
BLOCK_ELEMENTS = 1 << 20


def cast_rays(
    origin: np.ndarray, directions: np.ndarray, walls: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Nearest hit of each ray on the segments.

    ``origin`` ``(2,)`` m, ``directions`` ``(N, 2)`` unit vectors, ``walls`` ``(M, 2, 2)`` m
    (all in one frame). Returns ``(t, idx)``: ``(N,)`` float64 distance (m) to the nearest hit
    along each ray (``inf`` where nothing is hit) and ``(N,)`` int64 index of that wall (-1 none).

    Solves ``o + t d = p + u e`` for all (ray, wall) pairs at once: with ``w = p - o``,
    ``t = (w x e) / (d x e)`` and ``u = (w x d) / (d x e)``; a hit needs ``t > 0``, ``0 <= u <= 1``.
    Maps with many walls are cast in blocks of walls (at most :data:`BLOCK_ELEMENTS` pairs each),
    so memory stays bounded.
    """
    o = np.asarray(origin, dtype=np.float64)
    d = np.asarray(directions, dtype=np.float64)
    walls = np.asarray(walls, dtype=np.float64)
    n, m = d.shape[0], walls.shape[0]
    block = max(1, BLOCK_ELEMENTS // max(n, 1))
    best_t = np.full(n, np.inf)
    best_i = np.full(n, -1, dtype=np.int64)
    for k0 in range(0, m, block):
        t, i = _cast_block(o, d, walls[k0 : k0 + block])
        closer = t < best_t
        best_t = np.where(closer, t, best_t)
        best_i = np.where(closer, i + k0, best_i)
    return best_t, best_i


def ray_hits(
    dx: np.ndarray, dy: np.ndarray, ex: np.ndarray, ey: np.ndarray, wx: np.ndarray, wy: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """``(t, hit)`` of rays ``o + t d`` against segments ``p + u e`` (``w = p - o``; the arrays
    broadcast): the distance along each ray and whether it is a hit (``t > 0``, ``0 <= u <= 1``,
    not parallel). :func:`cast_rays` and the sweep caster both use it, so their hits are equal."""
    denom = dx * ey - dy * ex
    parallel = np.abs(denom) < 1e-12
    inv = 1.0 / np.where(parallel, 1.0, denom)
    t = (wx * ey - wy * ex) * inv
    u = (wx * dy - wy * dx) * inv
    return t, ~parallel & (t > 1e-9) & (u >= -1e-12) & (u <= 1.0 + 1e-12)


def _cast_block(o: np.ndarray, d: np.ndarray, walls: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    p = walls[:, 0, :]
    e = walls[:, 1, :] - p
    w = p - o
    dx, dy = d[:, 0:1], d[:, 1:2]  # (N, 1)
    ex, ey = e[:, 0], e[:, 1]  # (M,)
    wx, wy = w[:, 0], w[:, 1]
    t, hit = ray_hits(dx, dy, ex, ey, wx, wy)  # (N, M)
    t = np.where(hit, t, np.inf)
    idx = np.argmin(t, axis=1)
    tmin = t[np.arange(t.shape[0]), idx]
    return tmin, idx
