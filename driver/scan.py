"""A scan in SI units, as the driver yields it and the service and segmenter consume it."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

#: The LMS1xx measures up to 20 m; beyond that there is no echo.
LMS100_RANGE_MAX_M = 20.0
#: Returns nearer than this are not trusted (window reflections, the device's own housing).
LMS100_RANGE_MIN_M = 0.05


def beam_angles(angle_min: float, increment: float, n: int) -> np.ndarray:
    """``(n,)`` float64 beam angles, rad: ``angle_min + i * increment``."""
    return angle_min + increment * np.arange(n, dtype=np.float64)


@dataclass(frozen=True, eq=False)
class Scan:
    """One scan in the sensor frame (ROS REP 103: x forward, y left, angles counter-clockwise).

    ``ranges`` is a read-only ``(N,)`` float32 array in metres, NaN where there was no echo (the
    device sent 0) and nothing else. Beam ``i`` points at ``angle_min + i * angle_increment`` rad,
    where the sensor-frame angle is the device angle minus 90 deg. ``intensities`` is ``(N,)``
    float32 (raw remission values as sent) or ``None``.

    Times: ``stamp`` is the host time (float seconds since the Unix epoch) at which the scan's
    telegram was received; ``scan_time`` the host time of the first beam, estimated from the device
    clock; ``time_increment`` the seconds between beams; ``scan_period`` the seconds between scans.
    ``device_time_us`` is the device clock at scan start (microseconds since power-up, wraps at
    2**32).
    """

    ranges: np.ndarray
    angle_min: float
    angle_increment: float
    stamp: float
    scan_time: float
    time_increment: float
    scan_period: float
    device_time_us: int
    scan_counter: int
    telegram_counter: int
    serial_number: int = 0
    device_status: tuple[int, int] = (0, 0)
    range_min: float = LMS100_RANGE_MIN_M
    range_max: float = LMS100_RANGE_MAX_M
    intensities: np.ndarray | None = None
    seq: int = 0
    _angles: list[np.ndarray] = field(default_factory=list, repr=False, compare=False)

    @property
    def n_beams(self) -> int:
        return int(self.ranges.shape[0])

    @property
    def angles(self) -> np.ndarray:
        """``(N,)`` float64 beam angles in rad, sensor frame (computed once, cached)."""
        if not self._angles:
            self._angles.append(beam_angles(self.angle_min, self.angle_increment, self.n_beams))
        return self._angles[0]

    @property
    def angle_max(self) -> float:
        return self.angle_min + self.angle_increment * (self.n_beams - 1)
