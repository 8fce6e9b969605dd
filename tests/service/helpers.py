"""Scans and lines the output and schema tests publish (an LMS100-like 270 deg field of view)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from driver.scan import Scan
from segmenter.line import Line


def make_test_scan(
    n: int = 271,
    *,
    seed: int = 1,
    nan_every: int = 17,
    intensities: bool = True,
    ranges: np.ndarray | None = None,
    **fields: Any,
) -> Scan:
    """A scan of ``n`` beams over 270 deg: ranges uniform in 0.1..19 m (float32, seeded by
    ``seed``) with NaN at every ``nan_every``-th beam, unless ``ranges`` is given; random
    intensities 0..255 when ``intensities``. ``fields`` override the other :class:`Scan` fields
    (time stamps s, counters)."""
    rng = np.random.default_rng(seed)
    if ranges is None:
        ranges = rng.uniform(0.1, 19.0, n).astype(np.float32)
        ranges[::nan_every] = np.nan
    values: dict[str, Any] = {
        "angle_min": -3 * math.pi / 4,
        "angle_increment": math.radians(270 / (n - 1)),
        "stamp": 1_700_000_000.125,
        "scan_time": 1_700_000_000.1,
        "time_increment": 1 / 50 / 360,
        "scan_period": 0.02,
        "device_time_us": 123_456_789,
        "scan_counter": 4242,
        "telegram_counter": 4243,
        "intensities": rng.uniform(0, 255, n).astype(np.float32) if intensities else None,
    }
    values.update(fields)
    return Scan(ranges=ranges, **values)


def make_test_line(
    start: tuple[float, float], end: tuple[float, float], *, n_inliers: int, **fields: Any
) -> Line:
    """A line from ``start`` to ``end`` (m) on beams ``0..n_inliers - 1``; ``fields`` override
    ``rho`` (1 m), ``alpha`` (0 rad), ``covariance`` (identity) and ``rms`` (0 m)."""
    values: dict[str, Any] = {"rho": 1.0, "alpha": 0.0, "covariance": np.eye(2), "rms": 0.0}
    values.update(fields)
    return Line(
        start=start,
        end=end,
        n_inliers=n_inliers,
        first_beam=0,
        last_beam=n_inliers - 1,
        **values,
    )
