"""Scans for the reader tests: a rectangular room seen from inside, and the files that hold it."""

from __future__ import annotations

import gzip
import math
from pathlib import Path

import numpy as np


def room_ranges(angles: np.ndarray, half: tuple[float, float] = (4.0, 3.0)) -> np.ndarray:
    """``(N,)`` float64 m: the distance along each beam (rad) to the walls of a ``2 half[0]`` x
    ``2 half[1]`` m room whose centre is 0.5 m ahead of and 0.3 m right of the sensor."""
    c, s = np.cos(angles), np.sin(angles)
    x0, y0 = -0.5, 0.3  # the sensor in room coordinates
    with np.errstate(divide="ignore"):
        tx = np.where(c > 0, (half[0] - x0) / c, (-half[0] - x0) / c)
        ty = np.where(s > 0, (half[1] - y0) / s, (-half[1] - y0) / s)
    return np.minimum(np.abs(tx), np.abs(ty))


def carmen_geometry(n: int) -> np.ndarray:
    """The beam angles (rad) a CARMEN FLASER line of ``n`` beams stands for (180 / 361 beams:
    1 / 0.5 deg, centred on the forward axis)."""
    inc = math.radians(1.0 if n in (180, 181) else 0.5)
    return (np.arange(n) - (n - 1) / 2) * inc


def flaser_line(kind: str, ranges: np.ndarray, t: float) -> str:
    """One FLASER/RLASER line: n, ranges, laser pose, odometry, ipc time, host, logger time."""
    values = " ".join(f"{r:.3f}" for r in ranges)
    return f"{kind} {ranges.size} {values} 1.0 2.0 0.1 1.0 2.0 0.1 {t:.6f} pc {t + 0.01:.6f}"


def robotlaser_line(ranges: np.ndarray, start: float, inc: float, t: float, rmax: float) -> str:
    """One ROBOTLASER1 line with remissions 0..n-1; the laser at (1.5, -0.5) m heading 0.25 rad
    (the robot at (1.4, -0.6) m, 0.2 rad)."""
    values = " ".join(f"{r:.3f}" for r in ranges)
    rem = " ".join(str(i) for i in range(ranges.size))
    return (
        f"ROBOTLASER1 0 {start:.6f} {inc * (ranges.size - 1):.6f} {inc:.8f} {rmax} 0.01 0 "
        f"{ranges.size} {values} {ranges.size} {rem} 1.5 -0.5 0.25 1.4 -0.6 0.2 0 0 0.5 0.3 0 "
        f"{t:.6f} pc "
        f"{t + 0.01:.6f}"
    )


def write_carmen(path: Path, scans: int, beams: int, *, extra: list[str] = ()) -> Path:
    """A CARMEN log: a header comment, PARAM and ODOM lines, ``scans`` FLASER lines of the room
    (0.04 s apart from t = 1000 s), then the ``extra`` lines; gzip when ``path`` ends in .gz."""
    ranges = room_ranges(carmen_geometry(beams))
    lines = ["# CARMEN Logfile", "PARAM robot_front_laser_max 50.0 pc 0.0"]
    for k in range(scans):
        t = 1000.0 + 0.04 * k
        lines.append(f"ODOM 1.0 2.0 0.1 0 0 0 {t:.6f} pc {t:.6f}")
        lines.append(flaser_line("FLASER", ranges, t))
    text = "\n".join([*lines, *extra]) + "\n"
    if path.suffix == ".gz":
        path.write_bytes(gzip.compress(text.encode()))
    else:
        path.write_text(text)
    return path
