"""Random clutter for a scene: chairs, stools, bins, boxes and table legs at random places."""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np

from driver.errors import ConfigError

from .geometry import Pose
from .map import SceneBuilder, SceneMap


def add_clutter(
    scene: SceneMap,
    rng: np.random.Generator | int,
    n_objects: int = 8,
    *,
    keep_clear: Sequence[Pose] | None = None,
    clearance: float = 0.7,
    wall_clearance: float = 0.25,
    bounds: tuple[float, float, float, float] | None = None,
    inside: Callable[[float, float], bool] | None = None,
) -> SceneMap:
    """``scene`` with ``n_objects`` small objects added at random free places.

    Objects: a chair (four 3 cm legs), a stool (three legs), a bin (a 10-sided polygon of radius
    0.1-0.2 m), a box (0.3-0.7 m) or a single 4 cm post. Centres are drawn uniformly in
    ``bounds`` (``(x_min, y_min, x_max, y_max)`` m, default: the scene's), where ``inside(x, y)``
    holds if given, at least ``clearance`` m from every pose of ``keep_clear`` (default: the
    scene's poses) and ``wall_clearance`` m from every wall. The new segments come after the
    scene's walls, so old wall indices stay valid. Deterministic for ``rng``.
    """
    if n_objects < 0:
        raise ConfigError(f"n_objects must be >= 0, got {n_objects}")
    rng = np.random.default_rng(rng)
    poses = scene.poses if keep_clear is None else tuple(keep_clear)
    x0, y0, x1, y1 = scene.bounds() if bounds is None else bounds
    b = SceneBuilder(scene.name)
    placed = 0
    for _ in range(200 * max(n_objects, 1)):
        if placed >= n_objects:
            break
        cx, cy = float(rng.uniform(x0, x1)), float(rng.uniform(y0, y1))
        if inside is not None and not inside(cx, cy):
            continue
        if any(math.hypot(cx - p.x, cy - p.y) < clearance for p in poses):
            continue
        if _distance_to_walls(scene.walls, cx, cy) < wall_clearance + 0.4:
            continue
        kind = int(rng.integers(5))
        a = float(rng.uniform(0.0, 360.0))
        if kind == 0:
            _legs(b, cx, cy, a, 4, 0.21, 0.03)
        elif kind == 1:
            _legs(b, cx, cy, a, 3, 0.18, 0.025)
        elif kind == 2:
            b.polygon(cx, cy, float(rng.uniform(0.1, 0.2)), sides=10, angle_deg=a)
        elif kind == 3:
            b.box(cx, cy, float(rng.uniform(0.3, 0.7)), float(rng.uniform(0.3, 0.7)), a)
        else:
            b.box(cx, cy, 0.04, 0.04, a)
        placed += 1
    if not b._segments:
        return scene
    return scene.with_walls(np.array(b._segments, dtype=np.float64))  # reshaped to (K, 2, 2)


def _legs(
    b: SceneBuilder, cx: float, cy: float, angle_deg: float, n: int, radius: float, leg: float
) -> None:
    for k in range(n):
        a = math.radians(angle_deg) + 2 * math.pi * k / n
        b.box(cx + radius * math.cos(a), cy + radius * math.sin(a), leg, leg, angle_deg)


def _distance_to_walls(walls: np.ndarray, x: float, y: float) -> float:
    p = walls[:, 0]
    e = walls[:, 1] - p
    q = np.array([x, y]) - p
    t = np.clip(np.einsum("ij,ij->i", q, e) / np.einsum("ij,ij->i", e, e), 0.0, 1.0)
    d = q - t[:, None] * e
    return float(np.min(np.hypot(d[:, 0], d[:, 1])))
