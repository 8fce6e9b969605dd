"""What the Lms100 tests share."""

from __future__ import annotations

import threading
from collections.abc import Callable

from driver.lms100 import Lms100


def take(
    sensor: Lms100,
    n: int,
    *,
    limit_s: float = 10.0,
    until: Callable[[list], bool] | None = None,
) -> list:
    """The first ``n`` scans (or until ``until(scans)``), with a safety stop after ``limit_s``."""
    guard = threading.Timer(limit_s, sensor.stop)
    guard.start()
    out = []
    try:
        for scan in sensor.scans():
            out.append(scan)
            if (until is None and len(out) >= n) or (until is not None and until(out)):
                break
    finally:
        guard.cancel()
        guard.join()
    return out
