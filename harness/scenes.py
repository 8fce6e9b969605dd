"""Randomised scenes: a new room, corridor or hall for every draw, with its own sensor noise.

Where the built-in scenes (:mod:`fakesensor.scene.builtin`) are fixed maps,
:func:`generate_scene` draws one scene of a kind from a random generator: room sizes, wall
lengths, door and pillar positions, furniture, clutter density, the range noise (sigma 8 to
20 mm), the share of depth edges that give a mixed pixel, and dark stretches of wall that return
no echo. It builds on the fake sensor's scene model (:mod:`fakesensor.scene`); only the
evaluation suite (:mod:`harness.eval_suite`) draws from it. Kinds (:data:`KINDS`):

* ``office``: a room (4-12 x 3-8 m) with desks and cabinets, a door to a corridor outside.
* ``corridor``: 12-25 m long, 1.6-3.5 m wide, door recesses on one side, pillars on the other.
* ``hall``: an L-shaped hall (wings 15-30 m) with square pillars, racks and pallets.
* ``lab``: a small room crowded with benches, an island table and many chair legs.
* ``doorway``: a room with two or three doorways (what is behind them is seen through them),
  some with the door leaf swung open into the room.
* ``pillars``: a room with round pillars (32-sided: no facet is a line worth a truth).
* ``long_corridor``: a 30 m corridor seen along its length from near one end.
* ``furniture``: cabinets and shelves standing against the walls, 0-3 cm in front of them.
* ``oblique``: a room whose walls meet at no right angle (a random convex polygon).

Ground truth is the simulator's (:class:`~fakesensor.scene.simulator.TrueSegment`): one segment
per visible run of one wall, so a wall with a doorway gives two, and a cabinet in front of a wall
cuts it into the stretches seen beside the cabinet. A dark stretch (0.2-0.8 m of black paint, a
dark door leaf, a radiator or glass with nothing near behind it) returns no echo, as the LMS100
does (raw 0, read as NaN), and cuts the wall's truth in two, as a doorway onto a space beyond
the LMS100's 20 m would: the sensor cannot tell them apart, so no line is owed across either.

Deterministic for the generator's state; nothing else is random.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import numpy as np

from driver.errors import ConfigError
from fakesensor.scene.builtin import _chair, _door_leaf, _table_legs, _wall_with_gaps
from fakesensor.scene.clutter import _distance_to_walls, add_clutter
from fakesensor.scene.geometry import BeamGeometry, Pose
from fakesensor.scene.map import SceneBuilder, SceneMap
from fakesensor.scene.simulator import MeasurementModel, SceneSimulator

#: The kinds :func:`generate_scene` draws.
KINDS: tuple[str, ...] = (
    "office",
    "corridor",
    "hall",
    "lab",
    "doorway",
    "pillars",
    "long_corridor",
    "furniture",
    "oblique",
)

Polygon = list[tuple[float, float]]


@dataclass(frozen=True)
class Variation:
    """The ranges the per-scene draws come from (uniform; m, counts per m^2, ratios)."""

    sigma: tuple[float, float] = (0.008, 0.020)
    mixed_pixel_ratio: tuple[float, float] = (0.2, 0.8)
    clutter_per_m2: tuple[float, float] = (0.0, 0.12)
    max_clutter: int = 25
    dark_stretches: tuple[int, int] = (0, 3)  # inclusive
    dark_length: tuple[float, float] = (0.2, 0.8)  # a black door, radiator, poster
    pose_clearance: float = 0.5  # m from any wall or object

    def __post_init__(self) -> None:
        for name in ("sigma", "mixed_pixel_ratio", "clutter_per_m2", "dark_length"):
            lo, hi = getattr(self, name)
            if not (0.0 <= lo <= hi):
                raise ConfigError(f"variation {name} must be 0 <= low <= high, got {(lo, hi)}")
        if self.mixed_pixel_ratio[1] > 1.0:
            raise ConfigError("variation mixed_pixel_ratio must be within [0, 1]")
        if not (0 <= self.dark_stretches[0] <= self.dark_stretches[1]):
            raise ConfigError(f"variation dark_stretches must be counts, got {self.dark_stretches}")


DEFAULT_VARIATION = Variation()


@dataclass(frozen=True, eq=False)
class GeneratedScene:
    """One drawn scene: the map (its ``poses`` are free-space sensor poses), the measurement
    model drawn for it (``spurious_ratio`` 0: the caller sets it), the dark stretches
    ``(K, 2, 2)`` m, world frame, lying on walls of the map; for checks, the doorways
    (``(D, 2, 2)`` m, the gap between the wall ends) and the round pillars (``(P, 3)``: centre x,
    y and radius, m)."""

    scene: SceneMap
    model: MeasurementModel
    dark: np.ndarray
    clutter_objects: int  # asked for; fewer when the free space has no room left
    openings: np.ndarray
    pillars: np.ndarray

    def simulator(
        self,
        geometry: BeamGeometry,
        *,
        spurious: float = 0.0,
        seed: int = 0,
        path: Sequence[Pose] | None = None,
    ) -> SceneSimulator:
        """A simulator of this scene with ``spurious`` returns (ratio), seeded by ``seed``."""
        return SceneSimulator(
            self.scene,
            geometry,
            replace(self.model, spurious_ratio=spurious),
            path=path if path is not None else self.scene.poses,
            seed=seed,
            dark=self.dark,
        )


def generate_scene(
    kind: str,
    rng: np.random.Generator,
    *,
    n_poses: int = 4,
    variation: Variation = DEFAULT_VARIATION,
    name: str | None = None,
) -> GeneratedScene:
    """Draw one scene of ``kind`` (one of :data:`KINDS`) with ``n_poses`` sensor poses."""
    if kind not in KINDS:
        raise ConfigError(f"unknown scene kind {kind!r}; kinds: {', '.join(KINDS)}")
    if n_poses < 1:
        raise ConfigError(f"n_poses must be >= 1, got {n_poses}")
    b = SceneBuilder(name or kind)
    layout = _LAYOUTS[kind](b, rng)
    base = b.build(kind)
    dark = _dark_stretches(base, layout.dark_candidates(), rng, variation)
    poses = _draw_poses(base, layout, rng, n_poses, variation.pose_clearance)
    area = sum(_area(p) for p in layout.free)
    density = float(rng.uniform(*variation.clutter_per_m2)) * layout.clutter_scale
    n_clutter = min(variation.max_clutter, round(density * area))
    xs = [x for poly in layout.free for x, _y in poly]
    ys = [y for poly in layout.free for _x, y in poly]
    scene = add_clutter(
        base,
        rng,
        n_clutter,
        keep_clear=poses,
        clearance=0.8,
        bounds=(min(xs), min(ys), max(xs), max(ys)),
        inside=lambda x, y: any(_inside(poly, x, y) for poly in layout.free),
    )
    scene = SceneMap(name=scene.name, walls=scene.walls, poses=poses, kind=kind)
    model = MeasurementModel(
        sigma=float(rng.uniform(*variation.sigma)),
        mixed_pixel_ratio=float(rng.uniform(*variation.mixed_pixel_ratio)),
    )
    return GeneratedScene(
        scene=scene,
        model=model,
        dark=dark,
        clutter_objects=n_clutter,
        openings=np.array(layout.openings, dtype=np.float64).reshape(-1, 2, 2),
        pillars=np.array(layout.pillars, dtype=np.float64).reshape(-1, 3),
    )


# --- layouts --------------------------------------------------------------------------------


@dataclass
class _Layout:
    """What a kind's builder tells the common part: where poses may stand (polygons of free
    space), the outer walls that may have dark stretches, how headings are drawn, how much
    random clutter suits the kind."""

    free: list[Polygon]
    walls: list[tuple[float, float, float, float]]  # candidates for dark stretches
    heading: tuple[float, float] | None = None  # (centre, half width) rad; None: any
    clutter_scale: float = 1.0
    openings: list[tuple[float, float, float, float]] = field(default_factory=list)
    pillars: list[tuple[float, float, float]] = field(default_factory=list)  # (x, y, radius)

    def dark_candidates(self) -> list[tuple[float, float, float, float]]:
        """The wall pieces long enough (1.5 m) to carry a dark stretch."""
        return [w for w in self.walls if math.hypot(w[2] - w[0], w[3] - w[1]) >= 1.5]


def _u(rng: np.random.Generator, lo: float, hi: float) -> float:
    return float(rng.uniform(lo, hi))


def _rect(x0: float, y0: float, x1: float, y1: float) -> Polygon:
    return [(x0, y0), (x1, y0), (x1, y1), (x0, y1)]


def _room_walls(
    b: SceneBuilder, w: float, d: float, doors: dict[int, list[tuple[float, float]]]
) -> list[tuple[float, float, float, float]]:
    """The four walls of the room x 0..w, y 0..d (sides 0 bottom, 1 right, 2 top, 3 left), with
    door gaps ``doors[side] = [(from, to), ...]`` along each side (m from its first corner);
    returns the walls' pieces without gaps as (x1, y1, x2, y2)."""
    sides = [(0, 0, w, 0), (w, 0, w, d), (w, d, 0, d), (0, d, 0, 0)]
    pieces = []
    for k, (x1, y1, x2, y2) in enumerate(sides):
        gaps = doors.get(k, [])
        _wall_with_gaps(b, x1, y1, x2, y2, gaps)
        length = math.hypot(x2 - x1, y2 - y1)
        ux, uy = (x2 - x1) / length, (y2 - y1) / length
        t = 0.0
        for g0, g1 in [*sorted(gaps), (length, length)]:
            pieces.append((x1 + ux * t, y1 + uy * t, x1 + ux * g0, y1 + uy * g0))
            t = g1
    return pieces


def _openings(
    w: float, d: float, doors: dict[int, list[tuple[float, float]]]
) -> list[tuple[float, float, float, float]]:
    """The door gaps of the room x 0..w, y 0..d as (x1, y1, x2, y2) segments."""
    return [
        (*_side_point(w, d, side, g0), *_side_point(w, d, side, g1))
        for side, gaps in sorted(doors.items())
        for g0, g1 in gaps
    ]


def _door_gaps(
    rng: np.random.Generator, length: float, count: int, width: tuple[float, float] = (0.8, 1.0)
) -> list[tuple[float, float]]:
    """Up to ``count`` non-overlapping door gaps along a wall of ``length`` m, 0.5 m from its
    ends and from each other."""
    gaps: list[tuple[float, float]] = []
    for _ in range(20 * max(count, 1)):
        if len(gaps) >= count:
            break
        wd = _u(rng, *width)
        if length - 1.0 - wd <= 0:
            break
        g0 = _u(rng, 0.5, length - 0.5 - wd)
        if all(g0 + wd + 0.5 <= a or g0 >= b + 0.5 for a, b in gaps):
            gaps.append((g0, g0 + wd))
    return sorted(gaps)


def _side_point(w: float, d: float, side: int, t: float) -> tuple[float, float]:
    """The point ``t`` m along side ``side`` of the room x 0..w, y 0..d (see _room_walls)."""
    return [(t, 0.0), (w, t), (w - t, d), (0.0, d - t)][side]


def _side_length(w: float, d: float, side: int) -> float:
    return w if side % 2 == 0 else d


def _outside_box(b: SceneBuilder, w: float, d: float, side: int, depth: float) -> None:
    """A space ``depth`` m deep behind side ``side`` of the room (its three far walls), so that
    beams through a door there hit something (within range)."""
    far = [
        [(-1.0, 0.0), (-1.0, -depth), (w + 1.0, -depth), (w + 1.0, 0.0)],
        [(w, -1.0), (w + depth, -1.0), (w + depth, d + 1.0), (w, d + 1.0)],
        [(w + 1.0, d), (w + 1.0, d + depth), (-1.0, d + depth), (-1.0, d)],
        [(0.0, d + 1.0), (-depth, d + 1.0), (-depth, -1.0), (0.0, -1.0)],
    ][side]
    b.polyline(far)


def _office(b: SceneBuilder, rng: np.random.Generator) -> _Layout:
    w, d = _u(rng, 4.0, 12.0), _u(rng, 3.0, 8.0)
    side = int(rng.integers(4))
    doors = {side: _door_gaps(rng, _side_length(w, d, side), 1 + int(rng.integers(2)))}
    pieces = _room_walls(b, w, d, doors)
    _outside_box(b, w, d, side, _u(rng, 1.6, 2.5))
    for _ in range(int(rng.integers(1, 4))):  # desks: a pedestal, two legs, a chair
        cx, cy = _u(rng, 1.2, w - 1.2), _u(rng, 1.0, d - 1.0)
        b.box(cx - 0.55, cy, 0.4, 0.6)
        b.box(cx + 0.75, cy - 0.35, 0.05, 0.05).box(cx + 0.75, cy + 0.35, 0.05, 0.05)
        _chair(b, cx + 0.1, cy - 0.75, _u(rng, 0, 360))
    _against_walls(b, rng, w, d, int(rng.integers(0, 3)), doors)
    return _Layout(free=[_rect(0, 0, w, d)], walls=pieces, openings=_openings(w, d, doors))


def _corridor(b: SceneBuilder, rng: np.random.Generator, length: float | None = None) -> _Layout:
    length = length if length is not None else _u(rng, 12.0, 25.0)
    width = _u(rng, 1.6, 3.5)
    # bottom wall: door recesses 0.9-1.1 m wide, 0.1-0.3 m deep, every 4-9 m
    pts: list[tuple[float, float]] = [(0.0, 0.0)]
    x = _u(rng, 2.0, 6.0)
    while x < length - 2.0:
        wd, dp = _u(rng, 0.9, 1.1), _u(rng, 0.1, 0.3)
        pts += [(x, 0.0), (x, -dp), (x + wd, -dp), (x + wd, 0.0)]
        x += wd + _u(rng, 4.0, 9.0)
    pts.append((length, 0.0))
    b.polyline(pts)
    # top wall: rectangular pillars 0.3-0.6 m wide protruding 0.2-0.4 m, every 4-8 m (or none)
    pts = [(0.0, width)]
    if rng.random() < 0.7:
        x = _u(rng, 3.0, 6.0)
        while x < length - 1.0:
            pw, pd = _u(rng, 0.3, 0.6), _u(rng, 0.2, 0.4)
            pts += [(x, width), (x, width - pd), (x + pw, width - pd), (x + pw, width)]
            x += pw + _u(rng, 4.0, 8.0)
    pts.append((length, width))
    b.polyline(pts)
    b.wall(0.0, 0.0, 0.0, width).wall(length, 0.0, length, width)
    free = [_rect(0.0, 0.0, length, width - 0.45)]
    return _Layout(
        free=free,
        walls=[(0.0, 0.0, length, 0.0), (0.0, width, length, width)],
        clutter_scale=0.3,
    )


def _long_corridor(b: SceneBuilder, rng: np.random.Generator) -> _Layout:
    layout = _corridor(b, rng, length=30.0)
    x0, y0 = layout.free[0][0]
    _x1, y1 = layout.free[0][2]
    layout.free = [_rect(x0, y0, 5.0, y1)]  # near the start, looking along the 30 m
    layout.heading = (0.0, math.radians(25.0))
    return layout


def _hall(b: SceneBuilder, rng: np.random.Generator) -> _Layout:
    a, bw = _u(rng, 15.0, 30.0), _u(rng, 8.0, 14.0)  # wing A: x 0..a, y 0..bw
    c, dl = _u(rng, 8.0, 14.0), _u(rng, 12.0, 25.0)  # wing B: x 0..c, y bw..bw+dl
    c = min(c, a - 2.0)
    outline = [(0, 0), (a, 0), (a, bw), (c, bw), (c, bw + dl), (0, bw + dl)]
    b.polyline(outline, closed=True)
    step = _u(rng, 5.0, 8.0)
    for x in np.arange(step, a - 1.0, step):
        b.box(float(x), bw / 2, 0.5, 0.5)
    for y in np.arange(bw + step, bw + dl - 1.0, step):
        b.box(c / 2, float(y), 0.5, 0.5)
    # racks along walls, pallets in the open
    rl = _u(rng, 3.0, 6.0)
    b.box(_u(rng, rl / 2 + 1, a - rl / 2 - 1), 0.6, rl, 1.0)
    b.box(0.6, _u(rng, bw + rl / 2, bw + dl - rl / 2), 1.0, rl)
    for _ in range(int(rng.integers(1, 4))):
        b.box(_u(rng, 2, a - 2), _u(rng, 2, bw - 2), 1.2, 0.8, _u(rng, 0, 180))
    walls = [
        (float(p[0]), float(p[1]), float(q[0]), float(q[1]))
        for p, q in zip(outline, [*outline[1:], outline[0]], strict=True)
    ]
    return _Layout(free=[_rect(0, 0, a, bw), _rect(0, bw, c, bw + dl)], walls=walls)


def _lab(b: SceneBuilder, rng: np.random.Generator) -> _Layout:
    w, d = _u(rng, 6.0, 10.0), _u(rng, 5.0, 8.0)
    doors = {0: _door_gaps(rng, w, 1)}
    pieces = _room_walls(b, w, d, doors)
    _outside_box(b, w, d, 0, 2.0)
    # benches along the top and right walls, an island table with a cabinet under one half
    bl = _u(rng, 2.0, w - 2.0)
    b.box(_u(rng, bl / 2 + 0.2, w - bl / 2 - 0.2), d - 0.4, bl, 0.8)
    b.box(w - 0.4, d / 2, 0.8, _u(rng, 1.5, d - 2.5))
    cx, cy = _u(rng, 2.5, w - 2.5), _u(rng, 2.0, d - 2.0)
    _table_legs(b, cx, cy, 2.4, 1.2)
    b.box(cx - 0.6, cy, 1.0, 1.0)
    b.polygon(_u(rng, 1.0, w - 1.0), _u(rng, 1.0, d - 1.5), 0.2, sides=12)
    for _ in range(int(rng.integers(4, 9))):
        _chair(b, _u(rng, 0.8, w - 0.8), _u(rng, 0.8, d - 0.8), _u(rng, 0, 360))
    return _Layout(
        free=[_rect(0, 0, w, d)], walls=pieces, clutter_scale=2.0, openings=_openings(w, d, doors)
    )


def _doorway(b: SceneBuilder, rng: np.random.Generator) -> _Layout:
    w, d = _u(rng, 5.0, 10.0), _u(rng, 4.0, 8.0)
    sides = rng.permutation(4)[: int(rng.integers(2, 4))].tolist()
    doors = {s: _door_gaps(rng, _side_length(w, d, s), 1) for s in sides}
    pieces = _room_walls(b, w, d, doors)
    for s in sides:
        _outside_box(b, w, d, s, _u(rng, 1.5, 4.0))
        for g0, g1 in doors[s]:
            if rng.random() < 0.6:  # the leaf swung open into the room, 30-110 deg
                hinge_at_start = rng.random() < 0.5
                hx, hy = _side_point(w, d, s, g0 if hinge_at_start else g1)
                wall_dir = math.degrees(math.atan2(*_side_dir(s)[::-1]))
                swing = _u(rng, 30.0, 110.0)
                # into the room is to the left of each side's direction (counter-clockwise room)
                a = wall_dir + swing if hinge_at_start else wall_dir + 180.0 - swing
                _door_leaf(b, hx, hy, a, width=(g1 - g0) - 0.02)
    return _Layout(
        free=[_rect(0, 0, w, d)], walls=pieces, clutter_scale=0.5, openings=_openings(w, d, doors)
    )


def _side_dir(side: int) -> tuple[float, float]:
    return [(1.0, 0.0), (0.0, 1.0), (-1.0, 0.0), (0.0, -1.0)][side]


def _pillars(b: SceneBuilder, rng: np.random.Generator) -> _Layout:
    w, d = _u(rng, 8.0, 20.0), _u(rng, 6.0, 14.0)
    pieces = _room_walls(b, w, d, {})
    placed: list[tuple[float, float, float]] = []
    for _ in range(60):
        if len(placed) >= int(rng.integers(2, 7)):
            break
        r = _u(rng, 0.15, 0.4)
        x, y = _u(rng, 1.5, w - 1.5), _u(rng, 1.5, d - 1.5)
        if all(math.hypot(x - px, y - py) > r + pr + 1.5 for px, py, pr in placed):
            placed.append((x, y, r))
            b.polygon(x, y, r, sides=32, angle_deg=_u(rng, 0, 360))
    return _Layout(free=[_rect(0, 0, w, d)], walls=pieces, clutter_scale=0.5, pillars=placed)


def _furniture(b: SceneBuilder, rng: np.random.Generator) -> _Layout:
    w, d = _u(rng, 4.0, 9.0), _u(rng, 3.5, 7.0)
    pieces = _room_walls(b, w, d, {})
    _against_walls(b, rng, w, d, int(rng.integers(3, 7)), {})
    return _Layout(free=[_rect(0, 0, w, d)], walls=pieces, clutter_scale=0.5)


def _against_walls(
    b: SceneBuilder,
    rng: np.random.Generator,
    w: float,
    d: float,
    count: int,
    doors: dict[int, list[tuple[float, float]]],
) -> None:
    """``count`` cabinets or shelves (0.6-2.0 m wide, 0.3-0.6 m deep) standing 0-3 cm in front
    of the walls of the room x 0..w, y 0..d, clear of the doors and of each other."""
    taken: dict[int, list[tuple[float, float]]] = {s: list(g) for s, g in doors.items()}
    for _ in range(20 * max(count, 1)):
        if count <= 0:
            break
        side = int(rng.integers(4))
        length = _side_length(w, d, side)
        cw, cd, gap = _u(rng, 0.6, 2.0), _u(rng, 0.3, 0.6), _u(rng, 0.0, 0.03)
        if length - cw - 0.8 <= 0:
            continue
        t0 = _u(rng, 0.4, length - cw - 0.4)
        if any(t0 < g1 + 0.3 and t0 + cw > g0 - 0.3 for g0, g1 in taken.get(side, [])):
            continue
        taken.setdefault(side, []).append((t0, t0 + cw))
        mx, my = _side_point(w, d, side, t0 + cw / 2)
        ux, uy = _side_dir(side)
        nx, ny = -uy, ux  # into the room
        off = gap + cd / 2
        b.box(mx + nx * off, my + ny * off, cw, cd, math.degrees(math.atan2(uy, ux)))
        count -= 1


def _oblique(b: SceneBuilder, rng: np.random.Generator) -> _Layout:
    n = int(rng.integers(5, 8))
    rx, ry = _u(rng, 3.0, 7.0), _u(rng, 2.5, 5.0)
    while True:  # vertex angles at least 25 deg apart, so no wall is a sliver
        ang = np.sort(rng.uniform(0.0, 2 * math.pi, n))
        gaps = np.diff(np.concatenate([ang, [ang[0] + 2 * math.pi]]))
        if gaps.min() >= math.radians(25.0):
            break
    rot = _u(rng, 0.0, math.pi)
    c, s = math.cos(rot), math.sin(rot)
    pts = [
        (c * rx * math.cos(a) - s * ry * math.sin(a), s * rx * math.cos(a) + c * ry * math.sin(a))
        for a in ang.tolist()
    ]
    b.polyline(pts, closed=True)
    walls = [(*p, *q) for p, q in zip(pts, [*pts[1:], pts[0]], strict=True)]
    return _Layout(free=[pts], walls=walls)


_LAYOUTS = {
    "office": _office,
    "corridor": _corridor,
    "hall": _hall,
    "lab": _lab,
    "doorway": _doorway,
    "pillars": _pillars,
    "long_corridor": _long_corridor,
    "furniture": _furniture,
    "oblique": _oblique,
}


# --- common parts ---------------------------------------------------------------------------


def _dark_stretches(
    scene: SceneMap,
    candidates: list[tuple[float, float, float, float]],
    rng: np.random.Generator,
    variation: Variation,
) -> np.ndarray:
    """Dark stretches on some of the ``candidates`` (wall pieces), as ``(K, 2, 2)`` m."""
    lo, hi = variation.dark_stretches
    count = int(rng.integers(lo, hi + 1))
    out: list[list[list[float]]] = []
    for _ in range(count if candidates else 0):
        x1, y1, x2, y2 = candidates[int(rng.integers(len(candidates)))]
        length = math.hypot(x2 - x1, y2 - y1)
        dl = min(_u(rng, *variation.dark_length), 0.5 * length)
        t0 = _u(rng, 0.0, length - dl)
        ux, uy = (x2 - x1) / length, (y2 - y1) / length
        out.append([[x1 + ux * t0, y1 + uy * t0], [x1 + ux * (t0 + dl), y1 + uy * (t0 + dl)]])
    return np.array(out, dtype=np.float64).reshape(-1, 2, 2)


def _draw_poses(
    scene: SceneMap, layout: _Layout, rng: np.random.Generator, n: int, clearance: float
) -> tuple[Pose, ...]:
    """``n`` poses in the layout's free polygons (by area), ``clearance`` m from every wall."""
    areas = np.array([_area(p) for p in layout.free])
    poses: list[Pose] = []
    for _ in range(2000 * n):
        if len(poses) >= n:
            break
        poly = layout.free[int(rng.choice(len(areas), p=areas / areas.sum()))]
        xs, ys = [p[0] for p in poly], [p[1] for p in poly]
        x, y = _u(rng, min(xs), max(xs)), _u(rng, min(ys), max(ys))
        if not _inside(poly, x, y) or _distance_to_walls(scene.walls, x, y) < clearance:
            continue
        if layout.heading is None:
            th = _u(rng, -math.pi, math.pi)
        else:
            th = layout.heading[0] + _u(rng, -layout.heading[1], layout.heading[1])
        poses.append(Pose(x, y, th))
    if len(poses) < n:
        raise ConfigError(f"scene {scene.name!r}: found only {len(poses)} of {n} free poses")
    return tuple(poses)


def _area(poly: Polygon) -> float:
    """Area (m^2) of a simple polygon (shoelace)."""
    return 0.5 * abs(
        sum(
            x1 * y2 - x2 * y1 for (x1, y1), (x2, y2) in zip(poly, [*poly[1:], poly[0]], strict=True)
        )
    )


def _inside(poly: Polygon, x: float, y: float) -> bool:
    """Whether (x, y) is inside the simple polygon (even-odd rule)."""
    inside = False
    for (x1, y1), (x2, y2) in zip(poly, [*poly[1:], poly[0]], strict=True):
        if (y1 > y) != (y2 > y) and x < x1 + (y - y1) * (x2 - x1) / (y2 - y1):
            inside = not inside
    return inside
