"""The one scan type every capture reader yields, and what a read saw.

A :class:`LaserScan` is a scan as a file holds it, whatever the format: ranges in metres, beam
angles in radians (sensor frame, ROS REP 103: x forward, y left, counter-clockwise), a time stamp
when the file has one. :class:`ScanReadStats` counts the scans and the damaged records a reader
skipped (with the first few reasons), so a command can report them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from driver.errors import CaptureError
from driver.scan import beam_angles

#: reasons kept per read (the count goes on beyond them)
MAX_REASONS = 5


@dataclass(frozen=True, eq=False)
class LaserScan:
    """One scan read from a file.

    ``ranges`` ``(N,)`` float32 m, NaN where there was no echo or the value is outside the
    sensor's limits; ``angles`` ``(N,)`` float64 rad, sensor frame; ``stamp`` s (since the Unix
    epoch for most formats; since the first packet in pcapng.json; ``None`` when the file has
    no times); ``intensities`` ``(N,)`` float32 as the file gives them, or ``None``. ``source``
    says where in the file the scan came from (a topic, a CARMEN message name, ``LMDscandata``).
    ``pose``: ``(x m, y m, heading rad)`` of the sensor in the file's world frame when the file
    logs one with the scan (a CARMEN laser line's laser pose), else ``None``.
    """

    ranges: np.ndarray
    angles: np.ndarray
    stamp: float | None = None
    intensities: np.ndarray | None = None
    source: str = ""
    pose: tuple[float, float, float] | None = None

    @property
    def n_beams(self) -> int:
        return int(self.ranges.shape[0])

    @property
    def step(self) -> float:
        """The beam spacing ``angles[1] - angles[0]`` in rad (0 for fewer than two beams)."""
        return float(self.angles[1] - self.angles[0]) if self.angles.shape[0] >= 2 else 0.0


@dataclass
class ScanReadStats:
    """What a read saw: the format, scans yielded, damaged records skipped (and why), and
    notes worth telling the user (other topics or message kinds that were not read)."""

    format: str = ""
    scans: int = 0
    skipped: int = 0
    reasons: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)

    def skip(self, reason: str) -> None:
        """Count one damaged record; keep the first :data:`MAX_REASONS` reasons."""
        self.skipped += 1
        if len(self.reasons) < MAX_REASONS:
            self.reasons.append(reason)


def read_bytes(path: Path, n: int = -1) -> bytes:
    """The first ``n`` bytes of the file at ``path`` (all of it for -1); a
    :class:`~driver.errors.CaptureError` when it cannot be read."""
    try:
        with path.open("rb") as f:
            return f.read(n)
    except OSError as exc:
        raise CaptureError(f"{path}: cannot read: {exc.strerror or exc}") from exc


def spanned_angles(angle_min: float, angle_max: float, n: int) -> np.ndarray:
    """``(n,)`` float64 rad from ``angle_min`` to ``angle_max`` inclusive (one beam: the min)."""
    if n < 2:
        return np.full(n, angle_min, dtype=np.float64)
    return beam_angles(angle_min, (angle_max - angle_min) / (n - 1), n)


def clean_ranges(
    values: np.ndarray, range_min: float = 0.0, range_max: float = math.inf
) -> np.ndarray:
    """``(N,)`` float32 m with NaN for every value that is not a measured range: non-finite
    (ROS uses +-inf and NaN), 0 or less (no echo for most scanners), below ``range_min`` or at
    or beyond ``range_max`` (m; scanners report their maximum for no echo)."""
    r = np.array(values, dtype=np.float32, copy=True).reshape(-1)
    with np.errstate(invalid="ignore"):
        bad = ~np.isfinite(r) | (r <= 0.0) | (r < range_min) | (r >= range_max)
    r[bad] = np.nan
    return r
