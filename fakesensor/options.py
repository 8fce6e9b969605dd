"""From what a user asks for (a scene or map file, a replay, a pose, waypoints and a speed, beams)
to a scan source and :class:`~fakesensor.server.FakeSensor` arguments.

Shared by ``scanseg fakesensor`` and the pytest plugin, so both accept the same things.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from typing import Any

from driver.errors import ConfigError

#: Beams over the 270 deg field -> angular resolution (deg).
RESOLUTION_FOR_BEAMS: dict[int, float] = {541: 0.5, 1081: 0.25}

Waypoints = str | os.PathLike[str] | Sequence[Sequence[float | None]]


def resolution_for(beams: int) -> float:
    """The resolution (deg) that gives ``beams`` beams (541 or 1081)."""
    try:
        return RESOLUTION_FOR_BEAMS[int(beams)]
    except (KeyError, TypeError, ValueError):
        msg = f"beams must be 541 (0.5 deg) or 1081 (0.25 deg), not {beams!r}"
        raise ConfigError(msg) from None


def scan_config(beams: int | None, frequency: float | None) -> tuple[float, float]:
    """``(frequency Hz, resolution deg)`` for the given beams and/or frequency; what is left out
    is the LMS100's default (50 Hz / 541 beams; 1081 beams run at 25 Hz)."""
    resolution = 0.5 if beams is None else resolution_for(beams)
    if frequency is None:
        frequency = 50.0 if resolution == 0.5 else 25.0
    return float(frequency), resolution


def parse_pose(value: Any) -> Any:
    """A :class:`~fakesensor.scene.Pose` from a Pose, ``(x, y, deg)`` or the text ``"X,Y,DEG"``
    (m, m, deg)."""
    from fakesensor.scene import Pose

    if value is None or isinstance(value, Pose):
        return value
    try:
        parts = value.split(",") if isinstance(value, str) else list(value)
        x, y, deg = (float(v) for v in parts)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"pose {value!r}: need X,Y,DEG (m, m, deg)") from exc
    return Pose(x, y, math.radians(deg))


def build_source(
    *,
    scene: Any = None,
    replay: str | os.PathLike[str] | None = None,
    pace: str = "recorded",
    pose: Any = None,
    walk: bool = False,
    path: Waypoints | None = None,
    speed: float | None = None,
    loop: str = "bounce",
    frequency: float = 50.0,
    seed: int = 0,
) -> Any:
    """The scan source: a replay of ``replay``, else synthetic scans of ``scene`` (a built-in
    name, a JSON map or a map_server ``.yaml``; default ``office``).

    The sensor stands at ``pose`` (default: the scene's first pose), or walks: the waypoints of
    ``path`` (a waypoint file or a list, :mod:`fakesensor.scene.path`), or with ``walk`` the
    scene's own poses, at ``speed`` m/s (default 1) and one pose per scan at ``frequency`` Hz.
    """
    from fakesensor.sources import ReplaySource, SceneSource

    if replay is not None:
        if scene is not None or path is not None or walk or pose is not None:
            raise ConfigError("a replay has no scene, pose or path")
        return ReplaySource(replay, pace=pace)
    from fakesensor.scene import path as paths
    from fakesensor.scene import resolve_scene

    scene_map = resolve_scene(os.fspath(scene)) if isinstance(scene, str | os.PathLike) else scene
    scene_map = scene_map if scene_map is not None else resolve_scene("office")
    start = parse_pose(pose)
    poses = None
    if path is not None and walk:
        raise ConfigError("give a path or walk the scene's poses, not both")
    if path is not None:
        waypoints = (
            paths.load_waypoints(path) if isinstance(path, str | os.PathLike) else list(path)
        )
        poses = paths.walk(waypoints, speed or 1.0, frequency, loop=loop)
    elif walk and speed is not None:
        if not scene_map.poses:
            raise ConfigError(f"scene {scene_map.name!r} has no poses to walk; give a path")
        waypoints = [(p.x, p.y, math.degrees(p.theta)) for p in scene_map.poses]
        poses = paths.walk(waypoints, speed, frequency, loop=loop)
    elif speed is not None:
        raise ConfigError("a speed needs a path (or walk)")
    if poses is not None and start is not None:
        raise ConfigError("give a pose or a path, not both")
    return SceneSource(scene_map, pose=start, path=poses, walk=walk and poses is None, seed=seed)
