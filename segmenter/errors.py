"""The segmenter's errors (a segmenter error is no driver error)."""

from __future__ import annotations

from scanseg.errors import ScansegError


class SegmenterError(ScansegError, ValueError):
    """Invalid segmentation input or parameters."""
