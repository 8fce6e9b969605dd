"""Synthetic LMS100 scans of a scene, with ground truth.

The measurement model: the nearest hit along each beam up to ``range_max`` (20 m; beyond, no echo:
NaN), Gaussian range noise (the LMS100's 12 mm), spurious short returns on a given fraction of
beams, mixed pixels at depth edges (a beam straddling a foreground and a background surface reads
a range in between), dropouts, and dark surfaces: stretches of wall (``dark``, e.g. black paint or
a dark glass front) that return no echo. Readings are rounded to whole millimetres, as the device
sends them.

Ground truth (:class:`TrueSegment`): each visible run of one wall, i.e. consecutive beams whose
noise-free ray hits the same wall within ``range_max``; a run ends where another wall occludes
it, nothing is hit or the wall is dark. Its ``first_beam``/``last_beam`` are the first and last
beams of the run that measured the wall (not spurious, not a mixed pixel, not dropped out), and
``start``/``end`` are their exact hit points on the wall, in the sensor frame. A dark stretch
splits the run as an opening would: no echo is all the sensor gets there, the same as from a
doorway onto a space beyond ``range_max``, so no line is owed across it. A single dropped-out beam
does not split a run.

Everything is deterministic for ``(seed, index)``.
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Sequence
from dataclasses import dataclass

import numpy as np

from driver.errors import ConfigError

from .geometry import BeamGeometry, Pose
from .map import SceneMap
from .raycast import cast_rays
from .sweep import cast_beams


@dataclass(frozen=True)
class MeasurementModel:
    """How the simulated LMS100 measures. Lengths in m, ratios in [0, 1].

    ``spurious_ratio``: fraction of beams (any beam) that return a spurious echo at a uniformly
    random range between ``range_min`` and the true range (or ``range_max``).
    ``mixed_pixels``: at a depth edge (neighbouring beams on different walls whose true ranges
    differ by more than ``edge_jump``) one of the two beams, on a ``mixed_pixel_ratio`` fraction of
    the edges, reads a range between the foreground and the background.
    ``dropout_ratio``: fraction of the remaining valid beams that return no echo.
    """

    range_max: float = 20.0
    sigma: float = 0.012
    spurious_ratio: float = 0.0
    mixed_pixels: bool = True
    dropout_ratio: float = 0.0
    mixed_pixel_ratio: float = 0.5
    edge_jump: float = 0.2
    range_min: float = 0.05
    quantize_mm: bool = True

    def __post_init__(self) -> None:
        if not (math.isfinite(self.range_max) and self.range_max > 0):
            raise ConfigError(f"range_max must be > 0 m, got {self.range_max}")
        if not (0 <= self.range_min < self.range_max):
            raise ConfigError(f"range_min must be in [0, range_max), got {self.range_min}")
        if not (math.isfinite(self.sigma) and self.sigma >= 0):
            raise ConfigError(f"sigma must be >= 0 m, got {self.sigma}")
        for name in ("spurious_ratio", "dropout_ratio", "mixed_pixel_ratio"):
            v = getattr(self, name)
            if not (0.0 <= v <= 1.0):
                raise ConfigError(f"{name} must be in [0, 1], got {v}")
        if not (self.edge_jump > 0):
            raise ConfigError(f"edge_jump must be > 0 m, got {self.edge_jump}")


@dataclass(frozen=True)
class TrueSegment:
    """Ground truth: one visible run of one wall (see the module docstring).

    ``start``/``end``: m, sensor frame, exact hit points of ``first_beam``/``last_beam`` on the
    wall. ``n_beams``: the beams of the run that measured the wall.
    """

    wall: int
    first_beam: int
    last_beam: int
    start: tuple[float, float]
    end: tuple[float, float]
    n_beams: int

    @property
    def length(self) -> float:
        """m"""
        return math.hypot(self.end[0] - self.start[0], self.end[1] - self.start[1])


@dataclass(frozen=True, eq=False)
class SyntheticScan:
    """One simulated scan (arrays ``(N,)``, beam order, sensor frame)."""

    ranges: np.ndarray  # float32 m, NaN = no echo
    angles: np.ndarray  # float64 rad
    truth: tuple[TrueSegment, ...]
    pose: Pose
    true_ranges: np.ndarray  # float64 m, noise-free nearest hit (inf = nothing hit)
    wall_index: np.ndarray  # int64, wall of the nearest hit (-1 none), even beyond range_max
    outlier: np.ndarray  # bool, spurious or mixed-pixel reading
    index: int = 0
    angle_min: float = 0.0
    angle_increment: float = 0.0
    range_max: float = 20.0

    @property
    def n_beams(self) -> int:
        return int(self.ranges.shape[0])

    def points(self) -> np.ndarray:
        """``(N, 2)`` float64 measured points (m), sensor frame (NaN where no echo)."""
        r = self.ranges.astype(np.float64)
        return np.stack([r * np.cos(self.angles), r * np.sin(self.angles)], axis=1)


class SceneSimulator:
    """Scans of ``scene`` seen from the poses of ``path`` (or one ``pose``; by default the scene's
    :meth:`~fakesensor.scene.map.SceneMap.path`). Scan ``index`` is taken at
    ``path[index % len(path)]`` and is the same for the same ``(seed, index)``. Beams that hit a
    stretch of ``dark`` (``(K, 2, 2)`` segments on walls, m, world frame) read no echo."""

    def __init__(
        self,
        scene: SceneMap,
        geometry: BeamGeometry | None = None,
        model: MeasurementModel | None = None,
        *,
        path: Sequence[Pose] | None = None,
        pose: Pose | None = None,
        seed: int = 0,
        dark: np.ndarray | None = None,
    ) -> None:
        if path is not None and pose is not None:
            raise ConfigError("give a path or a pose, not both")
        self.scene = scene
        self.geometry = geometry if geometry is not None else BeamGeometry.lms100(0.5)
        self.model = model if model is not None else MeasurementModel()
        if pose is not None:
            path = (pose,)
        elif path is None:
            if not scene.poses:
                raise ConfigError(f"scene {scene.name!r} has no poses; give a path or a pose")
            path = scene.path()
        self.path: tuple[Pose, ...] = tuple(path)
        if not self.path:
            raise ConfigError("the path is empty")
        if not isinstance(seed, int) or seed < 0:
            raise ConfigError(f"seed must be an integer >= 0, got {seed!r}")
        self.seed = seed
        #: ``(K, 2, 2)`` m, world frame: wall stretches that return no echo
        self.dark = np.zeros((0, 2, 2)) if dark is None else np.asarray(dark, np.float64)
        if self.dark.ndim != 3 or self.dark.shape[1:] != (2, 2):
            raise ConfigError(f"dark stretches must be (K, 2, 2), got {self.dark.shape}")
        self._angles = self.geometry.angles()
        self._angles.setflags(write=False)
        self._cos, self._sin = np.cos(self._angles), np.sin(self._angles)

    def pose_at(self, index: int) -> Pose:
        return self.path[index % len(self.path)]

    def scan(self, index: int) -> SyntheticScan:
        """Scan ``index`` (>= 0) at :meth:`pose_at` ``(index)``."""
        if index < 0:
            raise ConfigError(f"scan index must be >= 0, got {index}")
        return self.scan_at(self.pose_at(index), index)

    def scans(self, start: int = 0, count: int | None = None) -> Iterator[SyntheticScan]:
        """Scans ``start``, ``start + 1``, ...; ``count`` of them, or endlessly (looping the
        path)."""
        i = start
        while count is None or i < start + count:
            yield self.scan(i)
            i += 1

    def scan_at(self, pose: Pose, index: int = 0) -> SyntheticScan:
        """A scan from an arbitrary ``pose``, with the noise of scan ``index``."""
        model = self.model
        n = self.geometry.n_beams
        c, s = math.cos(pose.theta), math.sin(pose.theta)
        dirs = np.stack([c * self._cos - s * self._sin, s * self._cos + c * self._sin], axis=1)
        g = self.geometry
        if g.n_beams * g.angle_increment < 2 * math.pi:  # evenly spaced, less than a turn
            angle0 = pose.theta + g.angle_min
            true_r, wall = cast_beams(
                pose.position, dirs, angle0, g.angle_increment, self.scene.walls
            )
        else:
            true_r, wall = cast_rays(pose.position, dirs, self.scene.walls)

        rng = np.random.default_rng([self.seed, index])
        noise = rng.standard_normal(n)
        spur_draw, spur_frac = rng.random(n), rng.random(n)
        edge_draw, edge_side, edge_mix = rng.random(n - 1), rng.random(n - 1), rng.random(n - 1)
        drop_draw = rng.random(n)

        visible = (wall >= 0) & (true_r < model.range_max)
        r = np.where(visible, true_r + model.sigma * noise, np.nan)
        outlier = np.zeros(n, dtype=bool)

        if model.mixed_pixels and n > 1:
            jump = np.abs(np.diff(np.where(visible, true_r, np.nan)))
            edge = (
                visible[:-1]
                & visible[1:]
                & (wall[:-1] != wall[1:])
                & (jump > model.edge_jump)
                & (edge_draw < model.mixed_pixel_ratio)
            )
            k = np.flatnonzero(edge)
            beam = k + (edge_side[k] < 0.5)
            near = np.minimum(true_r[k], true_r[k + 1])
            far = np.maximum(true_r[k], true_r[k + 1])
            r[beam] = near + (0.1 + 0.8 * edge_mix[k]) * (far - near) + model.sigma * noise[beam]
            outlier[beam] = True

        seen = visible  # beams whose wall can give an echo (truth runs are runs of these)
        if self.dark.shape[0]:
            on_dark = visible & _on_segments(pose.position + true_r[:, None] * dirs, self.dark)
            r[on_dark] = np.nan  # no echo, whether the beam was clean or a mixed pixel
            outlier &= ~on_dark
            seen = visible & ~on_dark

        spurious = spur_draw < model.spurious_ratio
        top = np.minimum(np.where(visible, true_r, model.range_max), model.range_max)
        lo = model.range_min
        r = np.where(spurious, lo + spur_frac * np.maximum(top - lo, 0.0), r)
        outlier |= spurious

        dropped = ~outlier & (drop_draw < model.dropout_ratio)
        r[dropped] = np.nan
        if model.quantize_mm:
            r = np.round(r * 1000.0) / 1000.0
        r[(r >= model.range_max) | (r < model.range_min)] = np.nan

        measured = visible & ~outlier & np.isfinite(r)
        truth = _truth(true_r, wall, seen, measured, self._cos, self._sin)
        ranges = r.astype(np.float32)
        ranges.setflags(write=False)
        for a in (true_r, wall, outlier):
            a.setflags(write=False)
        return SyntheticScan(
            ranges=ranges,
            angles=self._angles,
            truth=truth,
            pose=pose,
            true_ranges=true_r,
            wall_index=wall,
            outlier=outlier,
            index=index,
            angle_min=self.geometry.angle_min,
            angle_increment=self.geometry.angle_increment,
            range_max=model.range_max,
        )


def _on_segments(points: np.ndarray, segments: np.ndarray, tol: float = 1e-6) -> np.ndarray:
    """``(N,)`` bool: which ``(N, 2)`` points (m) lie within ``tol`` m of one of the ``(K, 2, 2)``
    segments (points at infinity lie on none)."""
    a = segments[None, :, 0]  # (1, K, 2)
    e = segments[None, :, 1] - a
    with np.errstate(invalid="ignore"):
        q = points[:, None, :] - a  # (N, K, 2)
        t = np.clip(np.sum(q * e, axis=-1) / np.sum(e * e, axis=-1), 0.0, 1.0)
        d = np.hypot(*np.moveaxis(q - t[..., None] * e, -1, 0))
    return np.any(d <= tol, axis=1)


def _truth(
    true_r: np.ndarray,
    wall: np.ndarray,
    visible: np.ndarray,
    measured: np.ndarray,
    cos: np.ndarray,
    sin: np.ndarray,
) -> tuple[TrueSegment, ...]:
    label = np.where(visible, wall, -1)
    bounds = np.flatnonzero(np.diff(label) != 0) + 1
    starts = np.concatenate([[0], bounds])
    ends = np.concatenate([bounds, [label.shape[0]]])
    out: list[TrueSegment] = []
    for a, b in zip(starts.tolist(), ends.tolist(), strict=True):
        if label[a] < 0:
            continue
        idx = np.flatnonzero(measured[a:b])
        if idx.shape[0] < 2:
            continue
        i, j = a + int(idx[0]), a + int(idx[-1])
        out.append(
            TrueSegment(
                wall=int(label[a]),
                first_beam=i,
                last_beam=j,
                start=(float(true_r[i] * cos[i]), float(true_r[i] * sin[i])),
                end=(float(true_r[j] * cos[j]), float(true_r[j] * sin[j])),
                n_beams=int(idx.shape[0]),
            )
        )
    return tuple(out)


def scan_sequence(
    scene: SceneMap,
    geometry: BeamGeometry | None = None,
    model: MeasurementModel | None = None,
    *,
    path: Sequence[Pose] | None = None,
    seed: int = 0,
    count: int | None = None,
) -> Iterator[SyntheticScan]:
    """Scans along ``path`` (default: the scene's walk), one per pose, looping; ``count`` scans
    or endlessly. For a streaming source: ``next()`` it once per scan period."""
    return SceneSimulator(scene, geometry, model, path=path, seed=seed).scans(0, count)
