"""Line segmentation of 2-D laser scans (numpy and one compiled per-scan kernel, no I/O).

``make_segmenter(method)(ranges, angles) -> list[Line]``; methods: the hybrid split + RANSAC of
the paper made robust (``"hybrid"``, the default) and the baselines ``"split"``, ``"split-merge"``
and ``"ransac"``.
"""

from __future__ import annotations

from .line import Line
from .methods import METHODS, Segmenter, make_segmenter, warm
from .params import Params

__all__ = ["METHODS", "Line", "Params", "Segmenter", "make_segmenter", "warm"]
