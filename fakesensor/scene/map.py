"""2D scene maps made of wall segments, and the primitives they are built from.

A :class:`SceneMap` is a set of line segments (walls, furniture faces, pillar faces, chair legs)
in a world frame, in metres, plus a few sensible sensor poses (the waypoints of a walk through the
scene). Maps are built from primitives -- polylines, boxes, regular polygons -- by
:class:`SceneBuilder`, which the built-in scenes and the JSON map files (:mod:`.mapfile`) share.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np

from driver.errors import ConfigError

from .geometry import Pose

#: Segments shorter than this (m) are dropped when a map is built.
MIN_WALL_LENGTH = 1e-4


@dataclass(frozen=True, eq=False)
class SceneMap:
    """A scene: ``walls`` is a read-only ``(M, 2, 2)`` float64 array of segment endpoints [m],
    world frame (``walls[k, 0]`` and ``walls[k, 1]`` are the two ends of wall ``k``).

    ``poses`` are sensible sensor poses in the scene (free space, facing something), in walking
    order: the waypoints of :meth:`path`. ``kind`` names the scene family (for builtins, the name).
    """

    name: str
    walls: np.ndarray
    poses: tuple[Pose, ...] = ()
    kind: str = ""

    def __post_init__(self) -> None:
        walls = np.array(self.walls, dtype=np.float64)
        if walls.ndim != 3 or walls.shape[1:] != (2, 2):
            raise ConfigError(f"scene {self.name!r}: walls must be (M, 2, 2), got {walls.shape}")
        if walls.shape[0] == 0:
            raise ConfigError(f"scene {self.name!r} has no walls")
        if not np.all(np.isfinite(walls)):
            raise ConfigError(f"scene {self.name!r}: wall coordinates must be finite")
        lengths = np.hypot(*(walls[:, 1] - walls[:, 0]).T)
        if np.any(lengths < MIN_WALL_LENGTH):
            raise ConfigError(f"scene {self.name!r}: walls shorter than {MIN_WALL_LENGTH} m")
        walls.setflags(write=False)
        object.__setattr__(self, "walls", walls)
        object.__setattr__(self, "poses", tuple(self.poses))
        if not self.kind:
            object.__setattr__(self, "kind", self.name)
        object.__setattr__(self, "_paths", {})  # path() results by arguments

    @property
    def n_walls(self) -> int:
        return int(self.walls.shape[0])

    def bounds(self) -> tuple[float, float, float, float]:
        """``(x_min, y_min, x_max, y_max)`` of all wall endpoints (m)."""
        pts = self.walls.reshape(-1, 2)
        lo, hi = pts.min(axis=0), pts.max(axis=0)
        return float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1])

    def with_walls(self, extra: np.ndarray, *, name: str | None = None) -> SceneMap:
        """A copy with the ``(K, 2, 2)`` segments ``extra`` appended (indices of old walls kept)."""
        extra = np.asarray(extra, dtype=np.float64).reshape(-1, 2, 2)
        return SceneMap(
            name=name or self.name,
            walls=np.concatenate([self.walls, extra], axis=0),
            poses=self.poses,
            kind=self.kind,
        )

    def path(
        self, spacing: float = 0.02, *, turn_step: float = math.radians(1.0), loop: str = "bounce"
    ) -> tuple[Pose, ...]:
        """A walk through :attr:`poses` (see :func:`interpolate_path`); by default 2 cm and 1 deg
        per pose, i.e. 1 m/s and 50 deg/s at one pose per scan at 50 Hz. The built-in scenes'
        poses are chosen so that the straight legs between consecutive poses stay in free space,
        hence the default ``loop="bounce"``: there and back."""
        key = (spacing, turn_step, loop)
        path = self._paths.get(key)  # type: ignore[attr-defined]
        if path is None:
            path = interpolate_path(self.poses, spacing, turn_step=turn_step, loop=loop)
            self._paths[key] = path  # type: ignore[attr-defined]
        return path


def interpolate_path(
    waypoints: Sequence[Pose],
    spacing: float = 0.05,
    *,
    turn_step: float = math.radians(2.0),
    loop: str = "open",
) -> tuple[Pose, ...]:
    """Poses along straight legs between ``waypoints``: at most ``spacing`` m and ``turn_step``
    rad apart; headings interpolated the short way round. One waypoint gives itself.

    ``loop``: ``"open"`` ends at the last waypoint; ``"closed"`` goes on back to the first (the
    result, repeated, is a continuous round); ``"bounce"`` walks there and back (repeated, it is
    continuous too, and never takes the last->first leg).
    """
    if spacing <= 0 or turn_step <= 0:
        raise ConfigError("path spacing and turn step must be > 0")
    if loop not in ("open", "closed", "bounce"):
        raise ConfigError(f"loop must be 'open', 'closed' or 'bounce', got {loop!r}")
    pts = list(waypoints)
    if not pts:
        raise ConfigError("a path needs at least one pose")
    if len(pts) == 1:
        return (pts[0],)
    if loop == "bounce":
        pts = pts + pts[-2::-1]
    elif loop == "closed":
        pts.append(pts[0])
    legs: list[np.ndarray] = []  # (n, 3) x, y, theta per leg
    for a, b in itertools.pairwise(pts):
        dist = math.hypot(b.x - a.x, b.y - a.y)
        dth = (b.theta - a.theta + math.pi) % (2 * math.pi) - math.pi
        n = max(1, math.ceil(dist / spacing), math.ceil(abs(dth) / turn_step))
        f = np.arange(n, dtype=np.float64) / n
        legs.append(np.stack([a.x + f * (b.x - a.x), a.y + f * (b.y - a.y), a.theta + f * dth], 1))
    if loop == "open":
        last = pts[-1]
        legs.append(np.array([[last.x, last.y, last.theta]]))
    return tuple(Pose(x, y, t) for x, y, t in np.concatenate(legs).tolist())


class SceneBuilder:
    """Collects wall segments from primitives; :meth:`build` makes the :class:`SceneMap`.

    All coordinates in metres, angles in degrees (``angle_deg``) as in the map file format.
    """

    def __init__(self, name: str) -> None:
        self.name = name
        self._segments: list[tuple[float, float, float, float]] = []
        self._poses: list[Pose] = []

    def wall(self, x1: float, y1: float, x2: float, y2: float) -> SceneBuilder:
        """One segment from ``(x1, y1)`` to ``(x2, y2)``."""
        if math.hypot(x2 - x1, y2 - y1) >= MIN_WALL_LENGTH:
            self._segments.append((float(x1), float(y1), float(x2), float(y2)))
        return self

    def polyline(self, points: Iterable[Sequence[float]], *, closed: bool = False) -> SceneBuilder:
        """Segments between consecutive ``points`` ``[[x, y], ...]``; ``closed`` adds the
        last->first segment."""
        pts = [(float(p[0]), float(p[1])) for p in points]
        if len(pts) < 2:
            raise ConfigError(f"scene {self.name!r}: a polyline needs >= 2 points")
        if closed:
            pts.append(pts[0])
        for (x1, y1), (x2, y2) in itertools.pairwise(pts):
            self.wall(x1, y1, x2, y2)
        return self

    def box(
        self, cx: float, cy: float, width: float, depth: float, angle_deg: float = 0.0
    ) -> SceneBuilder:
        """A closed rectangle centred at ``(cx, cy)``, ``width`` along its x axis and ``depth``
        along its y axis, turned by ``angle_deg`` counter-clockwise."""
        if width <= 0 or depth <= 0:
            raise ConfigError(f"scene {self.name!r}: box sizes must be > 0")
        a = math.radians(angle_deg)
        c, s = math.cos(a), math.sin(a)
        hw, hd = width / 2, depth / 2
        corners = [(-hw, -hd), (hw, -hd), (hw, hd), (-hw, hd)]
        return self.polyline(
            [(cx + c * u - s * v, cy + s * u + c * v) for u, v in corners], closed=True
        )

    def polygon(
        self, cx: float, cy: float, radius: float, sides: int = 12, angle_deg: float = 0.0
    ) -> SceneBuilder:
        """A regular polygon (a round pillar, a bin, a gas bottle) of circumradius ``radius``."""
        if radius <= 0 or sides < 3:
            raise ConfigError(f"scene {self.name!r}: polygon needs radius > 0 and >= 3 sides")
        a0 = math.radians(angle_deg)
        angles = [a0 + 2 * math.pi * k / sides for k in range(sides)]
        pts = [(cx + radius * math.cos(a), cy + radius * math.sin(a)) for a in angles]
        return self.polyline(pts, closed=True)

    def pose(self, x: float, y: float, theta_deg: float) -> SceneBuilder:
        """A sensible sensor pose (waypoint); heading in degrees."""
        self._poses.append(Pose(float(x), float(y), math.radians(theta_deg)))
        return self

    def build(self, kind: str = "") -> SceneMap:
        walls = merge_collinear(np.array(self._segments, dtype=np.float64).reshape(-1, 2, 2))
        return SceneMap(name=self.name, walls=walls, poses=tuple(self._poses), kind=kind)


def merge_collinear(walls: np.ndarray, tol: float = 1e-6) -> np.ndarray:
    """Join segments that lie on one line and touch or overlap into one segment.

    Two pieces of one straight wall are one wall to a LIDAR, so ground truth must not split them.
    ``walls`` ``(M, 2, 2)`` m; ``tol`` in m. A merged wall takes the place and the direction of
    its first piece; the others keep their order. Collinear pairs are found with numpy in blocks
    of rows, so maps of thousands of segments load quickly.
    """
    w = np.asarray(walls, dtype=np.float64).reshape(-1, 2, 2)
    m = w.shape[0]
    if m < 2:
        return w.copy()
    p = w[:, 0]
    d = w[:, 1] - p
    length = np.hypot(d[:, 0], d[:, 1])
    u = d / length[:, None]
    nrm = np.stack([-u[:, 1], u[:, 0]], axis=1)
    parent = np.arange(m)

    def find(i: int) -> int:
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = int(parent[i])
        return i

    block = max(1, (1 << 20) // m)
    for r0 in range(0, m, block):
        rows = slice(r0, min(m, r0 + block))
        # distances of both ends of every segment j from the line of segment i: (rows, m)
        d0 = np.einsum("ik,ijk->ij", nrm[rows], w[None, :, 0] - p[rows, None])
        d1 = np.einsum("ik,ijk->ij", nrm[rows], w[None, :, 1] - p[rows, None])
        ii, jj = np.nonzero((np.abs(d0) <= tol) & (np.abs(d1) <= tol))
        for i, j in zip((ii + r0).tolist(), jj.tolist(), strict=True):
            if i < j:
                ri, rj = find(i), find(j)
                if ri != rj:
                    parent[max(ri, rj)] = min(ri, rj)
    groups: dict[int, list[int]] = {}
    for i in range(m):
        groups.setdefault(find(i), []).append(i)
    pieces: list[tuple[int, np.ndarray]] = []  # (first member index, segment)
    for members in groups.values():
        if len(members) == 1:
            pieces.append((members[0], w[members[0]].copy()))
            continue
        k = members[0]
        origin, axis = p[k], u[k]
        spans = []
        for i in members:
            a, b = float((w[i, 0] - origin) @ axis), float((w[i, 1] - origin) @ axis)
            spans.append((min(a, b), max(a, b), i))
        spans.sort()
        runs: list[tuple[float, float, list[int]]] = []
        for a, b, i in spans:
            if runs and a <= runs[-1][1] + tol:
                lo, hi, group = runs[-1]
                runs[-1] = (lo, max(hi, b), [*group, i])
            else:
                runs.append((a, b, [i]))
        for lo, hi, group in runs:
            if len(group) == 1:  # nothing joined: the segment as it was
                pieces.append((group[0], w[group[0]].copy()))
            else:
                pieces.append((min(group), np.array([origin + lo * axis, origin + hi * axis])))
    pieces.sort(key=lambda t: t[0])
    return np.array([seg for _, seg in pieces], dtype=np.float64).reshape(-1, 2, 2)
