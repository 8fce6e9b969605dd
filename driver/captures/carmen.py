"""CARMEN logs (the text format of the Radish and SLAM benchmark logs), plain or gzip.

One message per line, fields separated by spaces; ``#`` lines are comments. Laser messages:

* ``FLASER`` / ``RLASER`` (front / rear laser, the old format): ``n r_1 .. r_n x y theta odom_x
  odom_y odom_theta ipc_timestamp hostname logger_timestamp`` (``x y theta``: the laser's
  pose). The line carries no angles: as CARMEN does, the geometry is guessed from ``n``: 180
  or 360 beams at 1 or 0.5 deg, 181 or 361 beams at 1 or 0.5 deg from -90 to 90 deg, any other
  ``n`` over 180 deg; beams centred on the forward axis, counter-clockwise from the right. Nor
  does it carry the maximum range: the log's ``PARAM robot_front_laser_max`` /
  ``robot_rear_laser_max`` lines give it when they come before the laser lines, and ranges at
  or beyond it are no echo (a SICK LMS2xx writes 81.83 m for no return);
* ``ROBOTLASER1`` / ``ROBOTLASER2`` and ``RAWLASER1`` .. ``RAWLASER4``: ``laser_type start_angle
  fov angular_resolution maximum_range accuracy remission_mode n r_1 .. r_n n_remissions
  remissions ...``, then (ROBOTLASER) laser and robot poses, velocities and safety distances, then
  ``ipc_timestamp hostname logger_timestamp``; beam ``i`` at ``start_angle + i *
  angular_resolution`` rad; ranges at or beyond ``maximum_range`` are no echo (NaN).

The laser pose (m, m, rad, the log's world frame) becomes :attr:`LaserScan.pose` (``None`` when
it does not parse).

Ranges are in metres; 0 or less is no echo. ``stamp``: the ipc timestamp, s. One message kind is
read: ``topic`` (e.g. ``"RLASER"``) or else the first laser kind of the log (logs often carry the
same laser twice, as ``ROBOTLASER1`` and ``RAWLASER1``). A line that does not parse is skipped and
counted.
"""

from __future__ import annotations

import gzip
import math
from collections.abc import Iterator
from pathlib import Path
from typing import IO

import numpy as np

from driver.captures.base import LaserScan, ScanReadStats, clean_ranges
from driver.errors import CaptureError
from driver.scan import beam_angles

OLD_LASERS: frozenset[str] = frozenset({"FLASER", "RLASER", "LASER3", "LASER4"})
NEW_LASERS: frozenset[str] = frozenset(
    {"ROBOTLASER1", "ROBOTLASER2", "RAWLASER1", "RAWLASER2", "RAWLASER3", "RAWLASER4"}
)
LASER_MESSAGES: frozenset[str] = OLD_LASERS | NEW_LASERS
#: message names that mark a text file as a CARMEN log (the laser ones and the common others)
CARMEN_MESSAGES: frozenset[str] = LASER_MESSAGES | frozenset(
    {"ODOM", "PARAM", "TRUEPOS", "SYNC", "NMEA-GGA", "NMEA-RMC", "POSITIONLASER"}
)
GZIP_MAGIC = b"\x1f\x8b"
#: the PARAM lines that give an old-format laser's maximum range (m)
_MAX_RANGE_PARAMS = {"robot_front_laser_max": "FLASER", "robot_rear_laser_max": "RLASER"}


def open_text(path: Path) -> IO[str]:
    """The file as text (gzip-decompressed when it starts with the gzip magic)."""
    with path.open("rb") as f:
        gz = f.read(2) == GZIP_MAGIC
    if gz:
        return gzip.open(path, "rt", encoding="utf-8", errors="replace")
    return path.open("r", encoding="utf-8", errors="replace")


def looks_like_carmen(text: str) -> bool:
    """True when the first non-comment lines of ``text`` start with CARMEN message names."""
    names = [ln.split(None, 1)[0] for ln in text.splitlines()[:200] if ln.strip()]
    names = [n for n in names if not n.startswith("#")][:20]
    return sum(n in CARMEN_MESSAGES for n in names) >= max(1, (len(names) + 1) // 2)


def old_geometry(n: int) -> tuple[float, float]:
    """``(angle_min, increment)`` rad of an ``FLASER``/``RLASER`` line of ``n`` beams."""
    if n in (180, 181):
        inc = math.radians(1.0)
    elif n in (360, 361):
        inc = math.radians(0.5)
    elif n > 1:
        inc = math.pi / (n - 1)
    else:
        inc = 0.0
    return -0.5 * inc * (n - 1), inc


class _Parser:
    """Laser lines -> LaserScan, with the geometry of old-format lines cached per beam count."""

    def __init__(self, angles: tuple[float, float] | None) -> None:
        self.span = angles  # (angle_min, angle_max) rad given by the user, else guessed
        self._angles: dict[tuple[float, float, int], np.ndarray] = {}
        #: m, the maximum range of the old-format lasers, from the log's PARAM lines
        self.max_range: dict[str, float] = {}

    def param(self, tokens: list[str]) -> None:
        """A ``PARAM name value ...`` line: keeps the old-format lasers' maximum ranges."""
        laser = _MAX_RANGE_PARAMS.get(tokens[1]) if len(tokens) > 2 else None
        if laser is not None:
            try:
                value = float(tokens[2])
            except ValueError:
                return
            if value > 0 and math.isfinite(value):
                self.max_range[laser] = value

    def _geometry(self, n: int, start: float, inc: float) -> np.ndarray:
        if self.span is not None:
            lo, hi = self.span
            start, inc = lo, (hi - lo) / (n - 1) if n > 1 else 0.0
        key = (start, inc, n)
        a = self._angles.get(key)
        if a is None:
            a = beam_angles(start, inc, n)
            a.flags.writeable = False
            self._angles[key] = a
        return a

    def parse(self, name: str, tokens: list[str]) -> LaserScan:
        if name in OLD_LASERS:
            n = int(tokens[1])
            if n < 1 or len(tokens) < 2 + n:
                raise ValueError(f"{n} beams announced, {len(tokens) - 2} values on the line")
            ranges = clean_ranges(
                np.array(tokens[2 : 2 + n], dtype=np.float64),
                range_max=self.max_range.get(name, math.inf),
            )
            rest = tokens[2 + n :]
            stamp = float(rest[6]) if len(rest) > 6 else None
            angles = self._geometry(n, *old_geometry(n))
            return LaserScan(ranges, angles, stamp, None, name, _pose(rest))
        start, _fov, inc, max_range = (float(t) for t in tokens[2:6])
        n = int(tokens[8])
        if n < 1 or len(tokens) < 10 + n:
            raise ValueError(f"{n} beams announced, fewer values on the line")
        ranges = clean_ranges(
            np.array(tokens[9 : 9 + n], dtype=np.float64),
            range_max=max_range if max_range > 0 else math.inf,
        )
        n_rem = int(tokens[9 + n])
        rem = tokens[10 + n : 10 + n + n_rem]
        intensities = np.array(rem, dtype=np.float32) if n_rem == n and len(rem) == n else None
        tail = tokens[10 + n + n_rem :]
        stamp = float(tail[-3]) if len(tail) >= 3 else None
        pose = _pose(tail) if name.startswith("ROBOTLASER") else None
        return LaserScan(ranges, self._geometry(n, start, inc), stamp, intensities, name, pose)


def _pose(tokens: list[str]) -> tuple[float, float, float] | None:
    """``(x, y, theta)`` from the first three of ``tokens``, or ``None`` when they are not three
    finite numbers."""
    try:
        pose = (float(tokens[0]), float(tokens[1]), float(tokens[2]))
    except (ValueError, IndexError):
        return None
    return pose if all(map(math.isfinite, pose)) else None


def read_carmen_scans(
    path: Path,
    stats: ScanReadStats,
    topic: str | None = None,
    angles: tuple[float, float] | None = None,
) -> Iterator[LaserScan]:
    """The laser scans of one message kind of a CARMEN log (see the module docstring).

    ``angles``: ``(angle_min, angle_max)`` rad of the first and last beam, replacing the
    geometry of the lines (``--angle-min`` / ``--angle-max``).
    """
    if topic is not None and topic not in LASER_MESSAGES:
        raise CaptureError(
            f"{path}: --topic {topic}: a CARMEN log's laser messages are "
            f"{', '.join(sorted(LASER_MESSAGES))}"
        )
    stats.format = "CARMEN log"
    parser = _Parser(angles)
    kind = topic
    found = False
    others: set[str] = set()
    try:
        with open_text(path) as f:
            for lineno, line in enumerate(f, 1):
                name = line[: line.find(" ")]
                if name not in LASER_MESSAGES:
                    if name == "PARAM":
                        parser.param(line.split())
                    continue
                if kind is None:
                    kind = name
                    stats.format = f"CARMEN log ({kind})"
                elif name != kind:
                    others.add(name)
                    continue
                found = True
                try:
                    yield parser.parse(name, line.split())
                except (ValueError, IndexError) as exc:
                    stats.skip(f"line {lineno} ({name}): {exc}")
    except (OSError, EOFError, gzip.BadGzipFile) as exc:
        stats.skip(f"the log cannot be read past this point: {exc}")
    if not found:
        want = kind or ", ".join(sorted(LASER_MESSAGES))
        have = f"; it has {', '.join(sorted(others))}" if others else ""
        raise CaptureError(f"{path}: read as a CARMEN log: no laser lines ({want}){have}")
    if others:
        stats.notes.append(f"also in the log: {', '.join(sorted(others))} (choose with --topic)")
