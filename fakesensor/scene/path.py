"""A path of waypoints walked at a given speed: one sensor pose per scan.

Waypoints are ``(x, y)`` or ``(x, y, heading_deg)`` in the scene's world frame (m, deg). A
waypoint without a heading faces the way the walk goes: the sensor turns on the spot at it, at
``turn_rate`` deg/s, then walks the next leg straight at ``speed`` m/s. A waypoint with a heading
is passed facing that way (the heading turns evenly along the legs around it).

Waypoint files are text, one waypoint a line, numbers separated by commas or white space, ``#``
starts a comment::

    # x [m]  y [m]  heading [deg, optional]
    1.0  2.0
    6.5  2.0
    6.5  8.0  90
"""

from __future__ import annotations

import itertools
import math
import os
from collections.abc import Sequence

from driver.errors import ConfigError

from .geometry import Pose
from .map import interpolate_path

#: One waypoint: x, y (m) and the heading (deg), or None to face along the walk.
Waypoint = tuple[float, float, float | None]
LOOPS = ("bounce", "closed", "open")


def waypoints_from(
    items: Sequence[Sequence[float | None]], *, source: str = "waypoints"
) -> list[Waypoint]:
    """Validated waypoints from ``[(x, y), (x, y, deg), (x, y, None), ...]``."""
    out: list[Waypoint] = []
    for i, item in enumerate(items):
        bad = ConfigError(f"{source}: waypoint {i + 1} must be x, y[, heading_deg], got {item!r}")
        raw = list(item)
        if len(raw) == 3 and raw[2] is None:
            raw = raw[:2]
        try:
            values = [float(v) for v in raw]  # type: ignore[arg-type]
        except (TypeError, ValueError):
            raise bad from None
        if len(values) not in (2, 3) or not all(math.isfinite(v) for v in values):
            raise bad
        out.append((values[0], values[1], values[2] if len(values) == 3 else None))
    if not out:
        raise ConfigError(f"{source}: no waypoints")
    return out


def load_waypoints(path: str | os.PathLike[str]) -> list[Waypoint]:
    """Read a waypoint file (format in this module's docstring)."""
    name = os.fspath(path)
    try:
        with open(name, encoding="utf-8") as f:
            lines = f.read().splitlines()
    except OSError as exc:
        raise ConfigError(f"cannot read waypoint file {name!r}: {exc.strerror}") from exc
    except UnicodeDecodeError as exc:
        raise ConfigError(f"waypoint file {name!r} is not text: {exc}") from exc
    rows = []
    for k, line in enumerate(lines, 1):
        text = line.split("#", 1)[0].replace(",", " ").split()
        if not text:
            continue
        try:
            rows.append([float(v) for v in text])
        except ValueError as exc:
            raise ConfigError(f"{name}:{k}: not numbers: {line.strip()!r}") from exc
    return waypoints_from(rows, source=name)


def walk(
    waypoints: Sequence[Sequence[float | None]],
    speed: float,
    frequency: float,
    *,
    turn_rate: float = 90.0,
    loop: str = "bounce",
) -> tuple[Pose, ...]:
    """The poses of a walk along ``waypoints``, one per scan at ``frequency`` Hz: ``speed`` m/s
    along the legs, ``turn_rate`` deg/s on the spot. ``loop``: ``"bounce"`` walks there and back,
    ``"closed"`` goes on from the last waypoint to the first, ``"open"`` stops at the last. A
    bounce or closed walk repeated is continuous (its last pose leads into its first)."""
    for name, value in (("speed", speed), ("frequency", frequency), ("turn_rate", turn_rate)):
        if not (math.isfinite(value) and value > 0):
            raise ConfigError(f"walk {name} must be > 0, got {value}")
    if loop not in LOOPS:
        raise ConfigError(f"walk loop must be one of {', '.join(LOOPS)}, not {loop!r}")
    pts = waypoints_from(waypoints)
    cyclic = loop != "open" and len(pts) > 1
    if loop == "bounce":
        pts = pts + pts[-2::-1]
    elif loop == "closed":
        pts = [*pts, pts[0]]
    legs: list[float] = []  # heading (rad) of each leg
    for (x0, y0, _), (x1, y1, _) in itertools.pairwise(pts):
        if math.hypot(x1 - x0, y1 - y0) > 1e-9:
            legs.append(math.atan2(y1 - y0, x1 - x0))
        else:
            legs.append(legs[-1] if legs else 0.0)
    poses: list[Pose] = []
    for j, (x, y, deg) in enumerate(pts):
        if deg is not None:
            headings = [math.radians(deg)]
        else:
            arriving = legs[j - 1] if j > 0 else None
            leaving = legs[j] if j < len(legs) else (legs[0] if cyclic else None)
            headings = [h for h in (arriving, leaving) if h is not None] or [0.0]
        for h in headings:
            pose = Pose(x, y, h)
            if not poses or pose != poses[-1]:
                poses.append(pose)
    out = interpolate_path(
        poses, speed / frequency, turn_step=math.radians(turn_rate) / frequency, loop="open"
    )
    if cyclic and len(out) > 1:
        out = out[:-1]  # it equals the first pose
    return out
