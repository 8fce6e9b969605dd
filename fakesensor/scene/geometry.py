"""Sensor poses and the LMS100 beam geometry (pure numpy).

Frames: the world frame of a :class:`~fakesensor.scene.map.SceneMap`, and the sensor frame of ROS
REP 103 (x forward, y left, angles counter-clockwise). A :class:`Pose` places the sensor frame in
the world frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from driver.errors import ConfigError
from driver.scan import beam_angles

#: The LMS100 field of view (deg) and its sensor-frame start angle (rad).
LMS100_FIELD_DEG = 270.0
LMS100_ANGLE_MIN = -0.75 * math.pi
#: Angular steps the LMS100 measures at (deg): 0.25 and 0.5 native, 1.0 by taking every other beam.
LMS100_STEPS_DEG = (0.25, 0.5, 1.0)


@dataclass(frozen=True)
class Pose:
    """Sensor pose in the world frame: position ``x``, ``y`` (m) and heading ``theta`` (rad).

    ``theta`` is the direction of the sensor's x axis (its 0 deg beam), counter-clockwise from the
    world x axis.
    """

    x: float
    y: float
    theta: float

    def __post_init__(self) -> None:
        if not all(math.isfinite(v) for v in (self.x, self.y, self.theta)):
            raise ConfigError(f"pose must be finite, got {self}")

    @property
    def position(self) -> np.ndarray:
        """``(2,)`` float64 position (m), world frame."""
        return np.array([self.x, self.y], dtype=np.float64)

    def to_world(self, points: np.ndarray) -> np.ndarray:
        """Sensor-frame points ``(..., 2)`` m -> world points ``(..., 2)`` m."""
        p = np.asarray(points, dtype=np.float64)
        c, s = math.cos(self.theta), math.sin(self.theta)
        return np.stack(
            [self.x + c * p[..., 0] - s * p[..., 1], self.y + s * p[..., 0] + c * p[..., 1]],
            axis=-1,
        )


@dataclass(frozen=True)
class BeamGeometry:
    """Beam directions of one scan: beam ``i`` points at ``angle_min + i * angle_increment`` rad
    (sensor frame)."""

    n_beams: int
    angle_min: float
    angle_increment: float

    def __post_init__(self) -> None:
        if self.n_beams < 1:
            raise ConfigError(f"n_beams must be >= 1, got {self.n_beams}")
        if not (math.isfinite(self.angle_min) and math.isfinite(self.angle_increment)):
            raise ConfigError("beam angles must be finite")
        if self.angle_increment <= 0.0:
            raise ConfigError(f"angle_increment must be > 0 rad, got {self.angle_increment}")

    @classmethod
    def lms100(cls, step_deg: float = 0.5) -> BeamGeometry:
        """The LMS100 field: 270 deg from -135 deg, at 1.0 / 0.5 / 0.25 deg (271 / 541 / 1081
        beams)."""
        if not any(abs(step_deg - s) < 1e-9 for s in LMS100_STEPS_DEG):
            raise ConfigError(
                f"LMS100 angular step must be one of {LMS100_STEPS_DEG} deg, got {step_deg}"
            )
        n = round(LMS100_FIELD_DEG / step_deg) + 1
        return cls(n_beams=n, angle_min=LMS100_ANGLE_MIN, angle_increment=math.radians(step_deg))

    @property
    def step_deg(self) -> float:
        return math.degrees(self.angle_increment)

    @property
    def angle_max(self) -> float:
        return self.angle_min + self.angle_increment * (self.n_beams - 1)

    def angles(self) -> np.ndarray:
        """``(n_beams,)`` float64 beam angles (rad), sensor frame."""
        return beam_angles(self.angle_min, self.angle_increment, self.n_beams)
