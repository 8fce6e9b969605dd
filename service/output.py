"""The seam between the service pipeline and its optional outputs (ROS 2, Foxglove, MCAP).

The pipeline builds each output once at start, then calls ``publish(scan, lines, seq)`` once per
scan, in scan order, from one thread (its publishing thread, after the zenoh puts), and
``close()`` once at exit. ``seq`` is the service's scan sequence number (the ``"seq"`` of the
zenoh messages). An output never blocks for long: the ROS 2 output puts with congestion control
DROP and the Foxglove server drops the oldest message of a slow client. An output that raises in
``publish`` should be logged and closed by the pipeline, not crash the acquisition.

Implementations: :class:`service.ros2.Ros2Output`, :class:`service.foxglove.FoxgloveOutput`,
:class:`service.foxglove.McapRecorder`. :func:`open_outputs` opens those that ``serve``'s config
asks for (``ros2 = true`` / ``[ros2]``, ``foxglove = PORT`` / ``[foxglove]``); their libraries
are imported only then, so the core runs without the ``[ros2]`` and ``[foxglove]`` extras.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any, Protocol, runtime_checkable

from scanseg.errors import ConfigError

if TYPE_CHECKING:
    from driver.scan import Scan
    from segmenter.line import Line


@runtime_checkable
class Output(Protocol):
    """Something that takes every scan with its lines."""

    def publish(self, scan: Scan, lines: Sequence[Line], seq: int) -> None: ...

    def close(self) -> None: ...


#: The Foxglove app's default connection is ws://localhost:8765.
DEFAULT_FOXGLOVE_PORT = 8765


def open_outputs(
    session: Any,
    *,
    ros2: Mapping[str, Any] | bool | None = None,
    foxglove: Mapping[str, Any] | int | bool | None = None,
) -> list[Output]:
    """The optional outputs ``scanseg serve`` was asked for, opened (the caller closes them).

    ``ros2``: ``None``/``False`` for none, ``True`` for the defaults, or the ``[ros2]`` table
    (keys of :class:`service.ros2.Ros2Config`). ``foxglove``: ``None``/``False`` for none, a port
    (``0`` = any free one), ``True`` for :data:`DEFAULT_FOXGLOVE_PORT`, or a table with ``host``,
    ``port``, ``frame_id``, ``scan_topic``, ``lines_topic``, ``line_width``. Bad values and
    missing extras raise :class:`~driver.errors.ConfigError`; on error nothing stays open.
    """
    outputs: list[Output] = []
    try:
        if ros2 is not None and ros2 is not False:
            from service.ros2 import Ros2Config, Ros2Output

            table = {} if ros2 is True else ros2
            if not isinstance(table, Mapping):
                raise ConfigError(f"ros2 must be true, false or a table, got {ros2!r}")
            outputs.append(Ros2Output(session, Ros2Config.from_mapping(table)))
        if foxglove is not None and foxglove is not False:
            from service.foxglove import FoxgloveOutput

            if foxglove is True:
                options: dict[str, Any] = {"port": DEFAULT_FOXGLOVE_PORT}
            elif isinstance(foxglove, int):
                options = {"port": foxglove}
            elif isinstance(foxglove, Mapping):
                allowed = {"host", "port", "frame_id", "scan_topic", "lines_topic", "line_width"}
                unknown = sorted(set(foxglove) - allowed)
                if unknown:
                    raise ConfigError(
                        f"unknown [foxglove] key(s) {', '.join(unknown)}; "
                        f"known: {', '.join(sorted(allowed))}"
                    )
                options = {"port": DEFAULT_FOXGLOVE_PORT, **foxglove}
            else:
                raise ConfigError(f"foxglove must be a port, true or a table, got {foxglove!r}")
            outputs.append(FoxgloveOutput(**options))
    except BaseException:
        for out in outputs:
            out.close()
        raise
    return outputs
