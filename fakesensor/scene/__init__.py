"""Synthetic scenes for the fake sensor and the evaluation: 2D maps of wall segments, ray casting
with the LMS100 measurement model, and ground-truth visible segments (pure numpy).

>>> sim = SceneSimulator(builtin_scene("office"), BeamGeometry.lms100(0.5),
...                      MeasurementModel(spurious_ratio=0.02), seed=1)
>>> scan = sim.scan(0)   # scan.ranges (541,) float32 m, scan.truth: the visible walls
"""

from .builtin import SCENES, builtin_scene
from .clutter import add_clutter
from .geometry import LMS100_ANGLE_MIN, LMS100_STEPS_DEG, BeamGeometry, Pose
from .map import SceneBuilder, SceneMap, interpolate_path, merge_collinear
from .mapfile import load_scene, resolve_scene, scene_from_dict, scene_to_dict
from .raycast import cast_rays
from .simulator import MeasurementModel, SceneSimulator, SyntheticScan, TrueSegment, scan_sequence

__all__ = [
    "LMS100_ANGLE_MIN",
    "LMS100_STEPS_DEG",
    "SCENES",
    "BeamGeometry",
    "MeasurementModel",
    "Pose",
    "SceneBuilder",
    "SceneMap",
    "SceneSimulator",
    "SyntheticScan",
    "TrueSegment",
    "add_clutter",
    "builtin_scene",
    "cast_rays",
    "interpolate_path",
    "load_scene",
    "merge_collinear",
    "resolve_scene",
    "scan_sequence",
    "scene_from_dict",
    "scene_to_dict",
]
