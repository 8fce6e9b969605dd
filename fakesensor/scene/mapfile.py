"""The JSON scene map file format, and :func:`load_scene`.

A map file is one JSON object; lengths in metres, angles in degrees, world frame (x right, y up,
angles counter-clockwise)::

    {
      "format": "scanseg-scene",            # required, exactly this
      "version": 1,                         # required, 1
      "name": "my-lab",                     # required, a non-empty string
      "walls":     [[x1, y1, x2, y2], ...],                       # single segments
      "polylines": [{"points": [[x, y], ...], "closed": false}],  # chains of segments
      "boxes":     [{"center": [x, y], "size": [w, d], "angle_deg": 0}],   # rectangles
      "polygons":  [{"center": [x, y], "radius": r, "sides": 12, "angle_deg": 0}],  # pillars
      "poses":     [[x, y, theta_deg], ...]  # sensible sensor poses, in walking order
    }

An example ships as ``fakesensor/scene/example_map.json`` (:data:`EXAMPLE_MAP`). Every key but
the first three is optional, but the map needs at least one segment. ``closed``
and ``angle_deg`` default to false and 0, ``sides`` to 12. A box of size ``[w, d]`` is ``w`` long
along its own x axis (turned by ``angle_deg``) and ``d`` deep. Segments that lie on one line and
touch or overlap are joined into one wall (one straight wall is one wall to a LIDAR). Unknown
keys, wrong types and non-finite numbers are errors (:class:`~driver.errors.ConfigError`).
"""

from __future__ import annotations

import json
import math
import os
from typing import Any

from driver.errors import ConfigError

from .builtin import SCENES, builtin_scene
from .map import SceneBuilder, SceneMap

#: The example map file shipped with the package.
EXAMPLE_MAP = os.path.join(os.path.dirname(__file__), "example_map.json")
FORMAT = "scanseg-scene"
VERSION = 1
_KEYS = {"format", "version", "name", "walls", "polylines", "boxes", "polygons", "poses"}


def load_scene(path: str | os.PathLike[str]) -> SceneMap:
    """Read a JSON map file (format in this module's docstring)."""
    try:
        with open(path, encoding="utf-8") as f:
            doc = json.load(f)
    except OSError as exc:
        raise ConfigError(f"cannot read scene file {os.fspath(path)!r}: {exc.strerror}") from exc
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ConfigError(f"scene file {os.fspath(path)!r} is not valid JSON: {exc}") from exc
    return scene_from_dict(doc, source=os.fspath(path))


def resolve_scene(name_or_path: str) -> SceneMap:
    """A built-in scene by name (:data:`SCENES`), else a map file by path: a map_server
    occupancy grid if it ends in ``.yaml`` / ``.yml`` (:mod:`.occupancy`), else a JSON map."""
    if name_or_path in SCENES:
        return builtin_scene(name_or_path)
    if not os.path.exists(name_or_path):
        raise ConfigError(
            f"{name_or_path!r} is neither a built-in scene ({', '.join(SCENES)}) nor a map file"
        )
    if name_or_path.lower().endswith((".yaml", ".yml")):
        from .occupancy import load_occupancy_scene

        return load_occupancy_scene(name_or_path)
    return load_scene(name_or_path)


def scene_from_dict(doc: Any, *, source: str = "<dict>") -> SceneMap:
    """Build a scene from a decoded map document."""
    where = f"scene {source}"
    if not isinstance(doc, dict):
        raise ConfigError(f"{where}: top level must be a JSON object")
    unknown = set(doc) - _KEYS
    if unknown:
        raise ConfigError(f"{where}: unknown keys {sorted(unknown)}; allowed: {sorted(_KEYS)}")
    if doc.get("format") != FORMAT:
        raise ConfigError(f"{where}: 'format' must be {FORMAT!r}")
    if doc.get("version") != VERSION:
        raise ConfigError(f"{where}: unsupported version {doc.get('version')!r} (want {VERSION})")
    name = doc.get("name")
    if not isinstance(name, str) or not name:
        raise ConfigError(f"{where}: 'name' must be a non-empty string")
    b = SceneBuilder(name)
    for i, w in enumerate(_list(doc, "walls", where)):
        b.wall(*_numbers(w, 4, f"{where}: walls[{i}]"))  # x1, y1, x2, y2
    for i, p in enumerate(_list(doc, "polylines", where)):
        ctx = f"{where}: polylines[{i}]"
        _keys(p, {"points"}, {"closed"}, ctx)
        pts = p["points"]
        if not isinstance(pts, list) or len(pts) < 2:
            raise ConfigError(f"{ctx}: 'points' must be a list of >= 2 [x, y]")
        points = [_numbers(q, 2, f"{ctx}.points[{k}]") for k, q in enumerate(pts)]
        closed = p.get("closed", False)
        if not isinstance(closed, bool):
            raise ConfigError(f"{ctx}.closed must be true or false")
        b.polyline(points, closed=closed)
    for i, p in enumerate(_list(doc, "boxes", where)):
        ctx = f"{where}: boxes[{i}]"
        _keys(p, {"center", "size"}, {"angle_deg"}, ctx)
        cx, cy = _numbers(p["center"], 2, f"{ctx}.center")
        w, d = _numbers(p["size"], 2, f"{ctx}.size")
        b.box(cx, cy, w, d, _number(p.get("angle_deg", 0.0), f"{ctx}.angle_deg"))
    for i, p in enumerate(_list(doc, "polygons", where)):
        ctx = f"{where}: polygons[{i}]"
        _keys(p, {"center", "radius"}, {"sides", "angle_deg"}, ctx)
        cx, cy = _numbers(p["center"], 2, f"{ctx}.center")
        sides = p.get("sides", 12)
        if not isinstance(sides, int) or isinstance(sides, bool) or sides < 3:
            raise ConfigError(f"{ctx}.sides must be an integer >= 3")
        radius = _number(p["radius"], f"{ctx}.radius")
        b.polygon(cx, cy, radius, sides, _number(p.get("angle_deg", 0.0), f"{ctx}.angle_deg"))
    for i, p in enumerate(_list(doc, "poses", where)):
        b.pose(*_numbers(p, 3, f"{where}: poses[{i}]"))  # x, y, theta_deg
    if not b._segments:
        raise ConfigError(f"{where}: the map has no segments")
    return b.build()


def scene_to_dict(scene: SceneMap) -> dict[str, Any]:
    """A map document for ``scene`` (its walls as single segments, poses in degrees)."""
    return {
        "format": FORMAT,
        "version": VERSION,
        "name": scene.name,
        "walls": [[float(v) for v in w.reshape(4)] for w in scene.walls],
        "poses": [[p.x, p.y, math.degrees(p.theta)] for p in scene.poses],
    }


def _list(doc: dict, key: str, where: str) -> list:
    value = doc.get(key, [])
    if not isinstance(value, list):
        raise ConfigError(f"{where}: {key!r} must be a list")
    return value


def _keys(obj: Any, required: set[str], optional: set[str], ctx: str) -> None:
    if not isinstance(obj, dict):
        raise ConfigError(f"{ctx} must be an object")
    missing = required - set(obj)
    if missing:
        raise ConfigError(f"{ctx}: missing {sorted(missing)}")
    unknown = set(obj) - required - optional
    if unknown:
        raise ConfigError(f"{ctx}: unknown keys {sorted(unknown)}")


def _number(v: Any, ctx: str) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        raise ConfigError(f"{ctx} must be a finite number, got {v!r}")
    return float(v)


def _numbers(v: Any, n: int, ctx: str) -> list[float]:
    if not isinstance(v, list) or len(v) != n:
        raise ConfigError(f"{ctx} must be a list of {n} numbers, got {v!r}")
    return [_number(x, ctx) for x in v]
