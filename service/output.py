"""The seam between the service pipeline and its optional outputs (ROS 2, Foxglove, MCAP).

The pipeline builds each output once at start, then calls ``publish(scan, lines, seq)`` once per
scan, in scan order, from one thread (its publishing thread, after the zenoh puts), and
``close()`` once at exit. ``seq`` is the service's scan sequence number (the ``"seq"`` of the
zenoh messages). An output never blocks for long: the ROS 2 output puts with congestion control
DROP and the Foxglove server drops the oldest message of a slow client. An output that raises in
``publish`` should be logged and closed by the pipeline, not crash the acquisition.

Implementations: :class:`service.ros2.Ros2Output`, :class:`service.foxglove.FoxgloveOutput`,
:class:`service.foxglove.McapRecorder`. ``serve`` opens those its config asks for
(:func:`service.cli.serve.make_outputs`); their libraries are imported only then, so the core
runs without the ``[ros2]`` and ``[foxglove]`` extras.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Protocol, runtime_checkable

if TYPE_CHECKING:
    from driver.scan import Scan
    from segmenter.line import Line


@runtime_checkable
class Output(Protocol):
    """Something that takes every scan with its lines."""

    def publish(self, scan: Scan, lines: Sequence[Line], seq: int) -> None: ...

    def close(self) -> None: ...
