"""ROS map_server occupancy grids (``map.yaml`` + its ``.pgm``) as scenes: the map robot people
already have of their building.

The ``.yaml`` is map_server's (only these keys are read; others are ignored)::

    image: map.pgm              # relative to the .yaml, or absolute
    resolution: 0.05            # m per cell
    origin: [-10.0, -5.0, 0.0]  # x, y (m) and yaw (rad) of the lower-left cell's corner
    negate: 0                   # optional (0)
    occupied_thresh: 0.65       # optional (0.65)
    free_thresh: 0.196          # optional (0.196)
    mode: trinary               # optional: trinary (default), scale or raw

A cell's occupancy from its grey value ``v`` (0..255; 16-bit images are scaled to 8 bits):
``p = (255 - v) / 255`` (``v / 255`` with ``negate``); it is occupied when
``p > occupied_thresh``. In ``raw`` mode ``v`` is the occupancy in percent (0..100; larger is
unknown), occupied when ``v / 100 > occupied_thresh``. Images are PGM (P5 binary, or P2 text), as
``map_saver`` writes them.

Every side of an occupied cell that faces a cell that is not occupied (free, unknown, or off the
map) is a wall face; faces along one grid line with the occupied side on the same side are joined
into one wall. So a straight wall of the map is one wall of the scene (one segment of ground
truth on each free side of it); a slanted one is a staircase of cell faces. Unknown cells are
transparent, as free space is. The scene gets one pose: at the free cell farthest from any
occupied cell (up to 2 m), facing +x.
"""

from __future__ import annotations

import math
import os
import re
from dataclasses import dataclass

import numpy as np

from driver.errors import ConfigError

from .geometry import Pose
from .map import SceneMap

#: How deep (m) the search for a default pose looks into free space.
POSE_CLEARANCE_MAX_M = 2.0
_MODES = ("trinary", "scale", "raw")


@dataclass(frozen=True)
class MapMetadata:
    """map_server's YAML: ``image`` path (resolved), ``resolution`` m/cell, ``origin`` (x m,
    y m, yaw rad) of the lower-left corner, thresholds (0..1), ``negate``, ``mode``."""

    image: str
    resolution: float
    origin: tuple[float, float, float]
    negate: bool = False
    occupied_thresh: float = 0.65
    free_thresh: float = 0.196
    mode: str = "trinary"


def _scalar(text: str) -> str:
    text = text.strip()
    if len(text) >= 2 and text[0] == text[-1] and text[0] in "'\"":
        return text[1:-1]
    return re.split(r"\s+#", text, maxsplit=1)[0].strip()


def parse_map_yaml(text: str, *, source: str = "<yaml>") -> dict[str, object]:
    """The top-level ``key: value`` pairs of a map_server YAML: scalars as strings, flow lists
    (``[a, b, c]``) and block lists (``- a`` lines) as lists of strings."""
    doc: dict[str, object] = {}
    pending: str | None = None  # a key whose value is a block list below it
    for k, raw in enumerate(text.splitlines(), 1):
        line = raw.split(" #", 1)[0].rstrip() if not raw.lstrip().startswith("#") else ""
        if not line.strip() or line.strip() in ("---", "..."):
            continue
        stripped = line.strip()
        if stripped.startswith("- ") and pending is not None:
            doc.setdefault(pending, [])
            doc[pending].append(_scalar(stripped[2:]))  # type: ignore[union-attr]
            continue
        key, sep, value = stripped.partition(":")
        if not sep or not key or line[0].isspace():
            raise ConfigError(f"{source}:{k}: not 'key: value': {raw.strip()!r}")
        key, value = key.strip(), value.strip()
        pending = None
        if not value:
            pending = key
        elif value.startswith("["):
            if not value.endswith("]"):
                raise ConfigError(f"{source}:{k}: {key}: a list must close on its line")
            doc[key] = [_scalar(v) for v in value[1:-1].split(",") if v.strip()]
        else:
            doc[key] = _scalar(value)
    return doc


def _float(doc: dict[str, object], key: str, source: str, default: float | None = None) -> float:
    value = doc.get(key)
    if value is None:
        if default is None:
            raise ConfigError(f"{source}: '{key}' is missing")
        return default
    try:
        number = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise ConfigError(f"{source}: {key} must be a number, got {value!r}") from None
    if not math.isfinite(number):
        raise ConfigError(f"{source}: {key} must be finite, got {value!r}")
    return number


def read_map_yaml(path: str | os.PathLike[str]) -> MapMetadata:
    """Read a map_server ``.yaml`` (keys in this module's docstring)."""
    name = os.fspath(path)
    try:
        with open(name, encoding="utf-8") as f:
            doc = parse_map_yaml(f.read(), source=name)
    except OSError as exc:
        raise ConfigError(f"cannot read map {name!r}: {exc.strerror}") from exc
    except UnicodeDecodeError as exc:
        raise ConfigError(f"map {name!r} is not a YAML text file: {exc}") from exc
    image = doc.get("image")
    if not isinstance(image, str) or not image:
        raise ConfigError(f"{name}: 'image' must name the map image")
    origin = doc.get("origin")
    if not isinstance(origin, list) or len(origin) not in (2, 3):
        raise ConfigError(f"{name}: 'origin' must be [x, y, yaw]")
    xyz = [_float({"origin": v}, "origin", name) for v in origin] + [0.0]
    resolution = _float(doc, "resolution", name)
    if resolution <= 0:
        raise ConfigError(f"{name}: resolution must be > 0 m per cell")
    negate = str(doc.get("negate", "0")).strip().lower() in ("1", "true", "yes")
    occ = _float(doc, "occupied_thresh", name, 0.65)
    free = _float(doc, "free_thresh", name, 0.196)
    mode = str(doc.get("mode", "trinary")).strip().lower()
    if mode not in _MODES:
        raise ConfigError(f"{name}: mode must be one of {', '.join(_MODES)}, not {mode!r}")
    if not os.path.isabs(image):
        image = os.path.join(os.path.dirname(os.path.abspath(name)), image)
    return MapMetadata(image, resolution, (xyz[0], xyz[1], xyz[2]), negate, occ, free, mode)


def read_pgm(path: str | os.PathLike[str]) -> np.ndarray:
    """A PGM image (P5 binary or P2 text) -> ``(rows, cols)`` uint8 grey values, row 0 at the
    top (16-bit images are scaled to 8 bits)."""
    name = os.fspath(path)
    try:
        with open(name, "rb") as f:
            data = f.read()
    except OSError as exc:
        raise ConfigError(f"cannot read map image {name!r}: {exc.strerror}") from exc
    magic = data[:2]
    if magic not in (b"P5", b"P2"):
        raise ConfigError(
            f"{name}: not a PGM image (P5/P2); map_saver writes .pgm, convert others to it"
        )
    fields: list[int] = []
    pos = 2
    while len(fields) < 3:  # width, height, maxval; '#' comments between them
        m = re.compile(rb"\s*(?:#[^\n]*\n\s*)*(\d+)").match(data, pos)
        if m is None:
            raise ConfigError(f"{name}: broken PGM header")
        fields.append(int(m.group(1)))
        pos = m.end()
    width, height, maxval = fields
    if width < 1 or height < 1 or not 1 <= maxval <= 65535:
        raise ConfigError(f"{name}: bad PGM size {width}x{height} / maxval {maxval}")
    count = width * height
    if magic == b"P5":
        pos += 1  # one white-space byte ends the header
        dtype = np.dtype(">u2") if maxval > 255 else np.dtype(np.uint8)
        raw = np.frombuffer(data, dtype=dtype, count=-1, offset=pos)
        if raw.size < count:
            raise ConfigError(f"{name}: PGM image data is short ({raw.size} of {count} pixels)")
        pixels = raw[:count].astype(np.int64)
    else:
        try:
            pixels = np.array(data[pos:].split()[:count], dtype=np.int64)
        except ValueError as exc:
            raise ConfigError(f"{name}: PGM text data is not numbers") from exc
        if pixels.size < count:
            raise ConfigError(f"{name}: PGM image data is short ({pixels.size} of {count})")
    grey = np.clip(pixels * 255 // maxval, 0, 255).astype(np.uint8)
    return grey.reshape(height, width)


def _occupancy(grey: np.ndarray, meta: MapMetadata) -> np.ndarray:
    """``(rows, cols)`` float64: each cell's occupancy 0..1 (NaN: unknown in ``raw`` mode)."""
    v = np.asarray(grey, dtype=np.float64)
    if meta.mode == "raw":
        return np.where(v <= 100, v / 100.0, np.nan)
    return v / 255.0 if meta.negate else (255.0 - v) / 255.0


def grid_walls(
    occupied: np.ndarray, resolution: float, origin: tuple[float, float, float]
) -> np.ndarray:
    """The wall faces of an occupancy grid: ``(M, 2, 2)`` float64 segments (m, world frame).

    ``occupied``: ``(rows, cols)`` bool, row 0 at the top of the map (image order). Each maximal
    run of faces along one grid line with the occupied cell on the same side is one segment."""
    occ = np.asarray(occupied, dtype=bool)[::-1]  # row 0 at the bottom: grid y goes up
    rows, cols = occ.shape
    pad = np.zeros((rows + 2, cols + 2), dtype=bool)
    pad[1:-1, 1:-1] = occ
    segments: list[np.ndarray] = []
    # faces between grid rows j-1 and j (horizontal lines y = j): occupied below or above
    below, above = pad[:-1, 1:-1], pad[1:, 1:-1]
    for faces in (below & ~above, above & ~below):
        line, start, stop = _runs(faces)
        segments.append(np.stack([start, line, stop, line], axis=1))
    # faces between grid columns i-1 and i (vertical lines x = i)
    left, right = pad[1:-1, :-1], pad[1:-1, 1:]
    for faces in (left & ~right, right & ~left):
        line, start, stop = _runs(faces.T)
        segments.append(np.stack([line, start, line, stop], axis=1))
    cells = np.concatenate(segments).astype(np.float64).reshape(-1, 2, 2)
    return Pose(*origin).to_world(cells * resolution)  # the grid's corner in the world


def _runs(faces: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Runs of True along each row of ``faces`` ``(lines, n)``: (line index, first, end) with
    ``end`` one past the last, all int64 ``(K,)``."""
    lines, n = faces.shape
    edge = np.zeros((lines, n + 2), dtype=np.int8)
    edge[:, 1:-1] = faces
    d = np.diff(edge, axis=1)
    li, start = np.nonzero(d == 1)
    _, stop = np.nonzero(d == -1)
    return li, start, stop


def default_pose(occupied: np.ndarray, free: np.ndarray, meta: MapMetadata) -> Pose:
    """The centre of the free cell farthest from every occupied one (up to
    :data:`POSE_CLEARANCE_MAX_M`), facing along the map's +x."""
    if not free.any():
        raise ConfigError(f"{meta.image}: the map has no free cell to put the sensor in")
    inside = free & ~occupied
    steps = max(1, int(POSE_CLEARANCE_MAX_M / meta.resolution))
    for _ in range(steps):  # erode free space; the last cells left are the deepest
        shrunk = inside.copy()
        shrunk[1:] &= inside[:-1]
        shrunk[:-1] &= inside[1:]
        shrunk[:, 1:] &= inside[:, :-1]
        shrunk[:, :-1] &= inside[:, 1:]
        shrunk[0, :] = shrunk[-1, :] = False
        shrunk[:, 0] = shrunk[:, -1] = False
        if not shrunk.any():
            break
        inside = shrunk
    rows, cols = np.nonzero(inside)
    centre = np.array([rows.mean(), cols.mean()])
    k = int(np.argmin((rows - centre[0]) ** 2 + (cols - centre[1]) ** 2))
    r, c = int(rows[k]), int(cols[k])
    u, v = (c + 0.5) * meta.resolution, (occupied.shape[0] - r - 0.5) * meta.resolution
    x, y = Pose(*meta.origin).to_world(np.array([u, v])).tolist()
    return Pose(x, y, meta.origin[2])


def load_occupancy_scene(path: str | os.PathLike[str]) -> SceneMap:
    """A scene from a map_server ``.yaml`` and its image (see this module's docstring)."""
    meta = read_map_yaml(path)
    grey = read_pgm(meta.image)
    occupied = _occupancy(grey, meta) > meta.occupied_thresh  # rules in the module docstring
    if not occupied.any():
        raise ConfigError(f"{meta.image}: no occupied cell, nothing for the LIDAR to see")
    free = _occupancy(grey, meta) < meta.free_thresh
    walls = grid_walls(occupied, meta.resolution, meta.origin)
    name = os.path.splitext(os.path.basename(os.fspath(path)))[0]
    pose = default_pose(occupied, free, meta)
    return SceneMap(name=name, walls=walls, poses=(pose,), kind="occupancy-grid")
