"""The built-in scenes: an office, a long corridor, an L-shaped hall and a cluttered lab.

Sizes are those of real buildings (doors 0.9-1.0 m, desks 1.6 x 0.8 m, pillars 0.4-0.5 m, chair
legs 3 cm). Seen from each scene's poses most walls are within the LMS100's 20 m, some beyond (the
far end of a corridor, the far legs of the hall), so scans have no-echo stretches too.
"""

from __future__ import annotations

import math
from functools import cache

from driver.errors import ConfigError

from .map import SceneBuilder, SceneMap

#: Names of the built-in scenes (also the scene kinds of the evaluation suite).
SCENES: tuple[str, ...] = ("office", "corridor", "hall", "lab")


def builtin_scene(name: str) -> SceneMap:
    """The built-in scene ``name`` (one of :data:`SCENES`)."""
    if name not in SCENES:
        raise ConfigError(f"unknown scene {name!r}; built-in scenes: {', '.join(SCENES)}")
    return _build(name)


@cache
def _build(name: str) -> SceneMap:
    return {"office": _office, "corridor": _corridor, "hall": _hall, "lab": _lab}[name]()


def _wall_with_gaps(
    b: SceneBuilder, x1: float, y1: float, x2: float, y2: float, gaps: list[tuple[float, float]]
) -> None:
    """A straight wall from (x1, y1) to (x2, y2) with openings; ``gaps`` are (from, to) distances
    along the wall (m)."""
    length = math.hypot(x2 - x1, y2 - y1)
    ux, uy = (x2 - x1) / length, (y2 - y1) / length
    t = 0.0
    for g0, g1 in sorted(gaps):
        b.wall(x1 + ux * t, y1 + uy * t, x1 + ux * g0, y1 + uy * g0)
        t = g1
    b.wall(x1 + ux * t, y1 + uy * t, x2, y2)


def _door_leaf(b: SceneBuilder, hx: float, hy: float, angle_deg: float, width: float = 0.9) -> None:
    """An open door leaf (4 cm thick) hinged at (hx, hy), swung to ``angle_deg`` (world frame)."""
    a = math.radians(angle_deg)
    cx, cy = hx + math.cos(a) * width / 2, hy + math.sin(a) * width / 2
    b.box(cx, cy, width, 0.04, angle_deg)


def _legs(
    b: SceneBuilder, cx: float, cy: float, hu: float, hv: float, leg: float, angle_deg: float
) -> None:
    """Four square legs (``leg`` m) centred at ``(+-hu, +-hv)`` m from (cx, cy), turned by
    ``angle_deg``."""
    a = math.radians(angle_deg)
    c, s = math.cos(a), math.sin(a)
    for u, v in ((-hu, -hv), (hu, -hv), (hu, hv), (-hu, hv)):
        b.box(cx + c * u - s * v, cy + s * u + c * v, leg, leg, angle_deg)


def _chair(
    b: SceneBuilder, cx: float, cy: float, angle_deg: float, leg: float = 0.03, spread: float = 0.42
) -> None:
    """An office chair seen at 0.3 m height: four legs (squares of ``leg`` m) ``spread`` apart."""
    h = spread / 2
    _legs(b, cx, cy, h, h, leg, angle_deg)


def _table_legs(
    b: SceneBuilder, cx: float, cy: float, width: float, depth: float, leg: float = 0.05
) -> None:
    """A table seen at 0.3 m height (axis-aligned): four legs at the corners."""
    _legs(b, cx, cy, width / 2 - leg, depth / 2 - leg, leg, 0.0)


def _office() -> SceneMap:
    """Two offices (10 x 7 m and 10 x 5 m) off a 2 m wide, 40 m long corridor."""
    b = SceneBuilder("office")
    # room A: x 0..10, y 0..7; door to the corridor at y 2.0..2.95 in the x = 10 wall,
    # two doors to room B (y = 7) at x 2.0..2.9 and 7.0..7.9
    b.wall(0, 0, 10, 0)
    _wall_with_gaps(b, 10, 0, 10, 12, [(2.0, 2.95), (9.0, 9.95)])
    _wall_with_gaps(b, 0, 7, 10, 7, [(2.0, 2.9), (7.0, 7.9)])
    # left wall with a window niche (0.25 m deep, 2.4 m wide)
    b.polyline([(0, 0), (0, 2.3), (-0.25, 2.3), (-0.25, 4.7), (0, 4.7), (0, 12)])
    b.wall(0, 12, 10, 12)
    # corridor: x 10..12, y -14..26 (its ends are beyond 20 m from most poses)
    _wall_with_gaps(b, 12, -14, 12, 26, [(10.0, 11.0), (30.0, 31.0)])
    b.wall(10, -14, 12, -14)
    b.wall(10, 26, 12, 26)
    b.wall(10, -14, 10, 0)
    b.wall(10, 12, 10, 26)
    # rooms across the corridor, seen through their doors
    b.polyline([(12, -4), (17, -4), (17, 0), (12, 0)])
    b.polyline([(12, 16), (18, 16), (18, 22), (12, 22)])
    # open door leaves
    _door_leaf(b, 10.0, 2.95, 160.0)
    _door_leaf(b, 2.0, 7.0, -120.0)
    _door_leaf(b, 12.0, -3.0, 20.0, width=1.0)
    # furniture in room A (desks at 0.3 m height: a drawer pedestal and two legs)
    for dx, dy in ((2.5, 1.6), (6.5, 1.6), (2.5, 4.6), (6.5, 4.6)):
        b.box(dx - 0.55, dy, 0.4, 0.6)  # pedestal
        b.box(dx + 0.75, dy - 0.35, 0.05, 0.05)
        b.box(dx + 0.75, dy + 0.35, 0.05, 0.05)
        _chair(b, dx + 0.1, dy - 0.75, 10.0 + 20 * dx)
    b.box(9.55, 5.5, 0.9, 2.0)  # bookshelf against the x = 10 wall
    b.box(0.45, 6.0, 0.9, 1.6)  # filing cabinets
    b.polygon(4.6, 6.7, 0.15, sides=10)  # waste bin
    # room B: a meeting table and a sideboard
    _table_legs(b, 5.0, 9.5, 3.0, 1.2)
    b.box(5.0, 11.75, 2.4, 0.5)
    for k in range(4):
        _chair(b, 4.0 + 0.7 * k, 8.6, 5.0 * k)
    for x, y, th in (
        (5.0, 3.4, 0),
        (8.2, 3.2, 60),
        (8.6, 2.4, -10),
        (11.0, 2.45, -90),
        (11.0, 0.0, -90),
        (11.0, 5.0, 90),
        (11.0, 9.5, 100),
        (8.5, 9.45, 180),
        (7.45, 8.0, 200),
        (2.45, 7.9, 270),
        (2.45, 6.2, 250),
        (1.2, 5.0, 270),
        (1.2, 3.3, -70),
        (3.5, 3.3, 0),
    ):
        b.pose(x, y, th)
    return b.build("office")


def _corridor() -> SceneMap:
    """A 50 m x 3 m corridor: pillars along one wall, door recesses in the other, a lobby with
    round pillars at the end."""
    b = SceneBuilder("corridor")
    length, width = 50.0, 3.0
    # bottom wall (y = 0): door recesses 1.0 m wide, 0.25 m deep, every 7 m
    pts: list[tuple[float, float]] = [(0.0, 0.0)]
    for x0 in range(4, int(length) - 2, 7):
        pts += [(x0, 0.0), (x0, -0.25), (x0 + 1.0, -0.25), (x0 + 1.0, 0.0)]
    pts.append((length, 0.0))
    b.polyline(pts)
    # top wall (y = 3): rectangular pillars 0.5 m wide, protruding 0.35 m, every 5 m
    pts = [(0.0, width)]
    for x0 in range(5, int(length), 5):
        pts += [
            (x0 - 0.25, width),
            (x0 - 0.25, width - 0.35),
            (x0 + 0.25, width - 0.35),
            (x0 + 0.25, width),
        ]
    pts.append((length, width))
    b.polyline(pts)
    b.wall(0, 0, 0, width)  # closed start
    # lobby at the far end: x 50..58, y -3..6, with two round pillars
    b.polyline(
        [(length, 0), (length, -3), (length + 8, -3), (length + 8, 6), (length, 6), (length, width)]
    )
    b.polygon(length + 3.0, 0.0, 0.25, sides=16)
    b.polygon(length + 3.0, 3.5, 0.25, sides=16)
    # a notice board, a fire extinguisher and a bin along the walls
    b.box(17.0, 0.04, 1.2, 0.08)
    b.polygon(23.0, 2.5, 0.09, sides=8)
    b.polygon(36.5, 0.2, 0.18, sides=10)
    for x in (3.0, 12.0, 22.0, 31.0, 41.0, 47.0):
        b.pose(x, 1.5, 0.0 if x < 30 else 180.0)
    b.pose(44.0, 1.2, 20.0).pose(53.0, 1.8, 180.0).pose(26.0, 1.8, 170.0).pose(8.0, 1.3, -10.0)
    return b.build("corridor")


def _hall() -> SceneMap:
    """An L-shaped hall (a 30 x 12 m wing and a 12 x 24 m wing) with pillars, racks and pallets."""
    b = SceneBuilder("hall")
    b.polyline([(0, 0), (30, 0), (30, 12), (12, 12), (12, 36), (0, 36)], closed=True)
    for x in (6.0, 12.0, 18.0, 24.0):
        b.box(x, 6.0, 0.5, 0.5)
    for y in (18.0, 24.0, 30.0):
        b.box(6.0, y, 0.5, 0.5)
    # racks along the walls, pallets in the open
    b.box(15.0, 11.0, 6.0, 1.0)
    b.box(27.0, 6.0, 1.0, 5.0)
    b.box(1.0, 27.0, 1.0, 6.0)
    b.box(20.0, 2.5, 1.2, 0.8, 15.0)
    b.box(9.0, 20.0, 1.2, 0.8, -30.0)
    b.box(3.5, 9.0, 1.2, 0.8)
    b.box(10.5, 32.0, 0.8, 1.2, 5.0)
    for x, y, th in (
        (4.0, 4.0, 20),
        (14.0, 4.0, 0),
        (24.0, 3.5, 30),
        (28.0, 2.0, 135),
        (28.5, 10.0, 160),
        (20.0, 8.5, 200),
        (9.0, 8.5, 110),
        (9.0, 15.0, 90),
        (3.0, 15.5, 120),
        (3.0, 22.0, 60),
        (3.5, 27.5, 80),
        (8.5, 29.0, 250),
        (8.5, 33.5, 200),
    ):
        b.pose(x, y, th)
    return b.build("hall")


def _lab() -> SceneMap:
    """A 9 x 7 m laboratory crowded with benches, an island table, chairs (legs only), a round
    column, equipment and gas bottles; its door opens to a 24 m corridor."""
    b = SceneBuilder("lab")
    _wall_with_gaps(b, 0, 0, 9, 0, [(6.8, 7.8)])
    b.polyline([(9, 0), (9, 7), (0, 7), (0, 0)])
    # corridor outside the door: y -2..0, x -8..16 (ends beyond 20 m from some poses)
    b.wall(-8, -2, 16, -2)
    b.wall(-8, -2, -8, 0)
    b.wall(16, -2, 16, 0)
    b.wall(-8, 0, 0, 0)
    b.wall(9, 0, 16, 0)
    _door_leaf(b, 7.8, 0.0, 120.0, width=1.0)
    # benches (cabinet fronts) along three walls
    b.box(3.0, 6.6, 5.0, 0.8)
    b.box(8.6, 3.8, 0.8, 4.0)
    b.box(0.4, 2.8, 0.8, 3.0)
    # island table: legs, a cabinet under one half
    _table_legs(b, 4.5, 3.5, 2.4, 1.2, leg=0.05)
    b.box(3.9, 3.5, 1.0, 1.0)
    # chairs and stools with thin legs
    for k, (x, y, a) in enumerate(
        (
            (2.5, 5.6, 10),
            (4.2, 5.5, -20),
            (6.0, 5.7, 35),
            (7.6, 2.5, 80),
            (7.6, 4.6, 100),
            (1.4, 1.4, -45),
            (5.6, 2.5, 15),
            (3.2, 2.3, 60),
        )
    ):
        _chair(b, x, y, a, leg=0.03 if k % 2 else 0.025, spread=0.42 if k % 3 else 0.36)
    b.polygon(6.0, 1.0, 0.2, sides=12)  # round column
    b.box(1.0, 5.8, 0.6, 0.6, 10.0)  # fridge
    b.box(2.1, 0.35, 0.7, 0.5)  # instrument rack
    for x, y in ((5.0, 0.15), (5.35, 0.15), (8.75, 0.8)):
        b.polygon(x, y, 0.11, sides=8)  # gas bottles
    b.polyline([(0.0, 4.5), (0.6, 4.9)])  # a cable tray panel
    for x, y, th in (
        (2.5, 1.0, 30),
        (1.5, 2.6, 60),
        (2.0, 4.8, -30),
        (4.5, 4.8, 0),
        (6.8, 4.6, -60),
        (6.8, 2.0, 250),
        (7.3, -0.5, 170),
        (7.3, -1.0, 180),
        (3.0, -1.0, 10),
        (-4.0, -1.0, 0),
    ):
        b.pose(x, y, th)
    return b.build("lab")
