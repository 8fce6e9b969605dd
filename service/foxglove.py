"""Foxglove output: a live websocket server for the Foxglove app, and MCAP recording.

Both use foxglove-sdk (the ``[foxglove]`` extra) and log the same two channels, each in a
:class:`foxglove.Context` of its own (so a server and a recorder never see each other's data):

- ``/scan`` (schema ``foxglove.LaserScan``, protobuf): ``timestamp`` = ``scan.scan_time``,
  ``frame_id``, ``start_angle`` / ``end_angle`` (rad, sensor frame: x forward, y left),
  ``ranges`` (m; NaN where there was no echo: foxglove's schema has no range limits and the app
  draws only finite ranges), ``intensities`` (raw remission, empty when absent);
- ``/lines`` (schema ``foxglove.SceneUpdate``): one entity ``id="lines"`` per scan, replacing the
  previous one, with one ``LinePrimitive`` of type ``LINE_LIST`` (2 points per line, z = 0, in m).

Log time of every message: ``scan.stamp`` (host receive time, ns), so an MCAP replays at the
pace it was recorded.

- :class:`FoxgloveOutput` (``scanseg serve --foxglove [PORT]``): ``start_server`` on
  ``host:port`` (port 0 = any free port; :attr:`FoxgloveOutput.port` tells which). The Foxglove
  app (desktop or app.foxglove.dev) connects to ``ws://HOST:PORT`` ("Open connection" ->
  "Foxglove WebSocket"); subprotocol ``foxglove.sdk.v1``.
- :class:`McapRecorder` (``scanseg record --mcap FILE``): an MCAP file the Foxglove app opens;
  zstd-compressed chunks by default.

Both follow :class:`service.output.Output`: ``publish(scan, lines, seq)`` per scan, ``close()``.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any, Self

import numpy as np

from driver.scan import Scan
from scanseg.errors import ConfigError

if TYPE_CHECKING:
    from segmenter.line import Line

_FOXGLOVE_EXTRA_HINT = "install the Foxglove extra: pip install 'scanseg[foxglove]'"
SUBPROTOCOL = "foxglove.sdk.v1"


def _foxglove() -> Any:
    try:
        import foxglove
        import foxglove.channels
        import foxglove.messages
    except ImportError as exc:
        raise ConfigError(
            f"the Foxglove output needs foxglove-sdk ({exc}); {_FOXGLOVE_EXTRA_HINT}"
        ) from exc
    return foxglove


def _ns(t: float) -> int:
    return round(t * 1e9)


class _Sink:
    """What :class:`FoxgloveOutput` and :class:`McapRecorder` share: a :class:`foxglove.Context`
    of their own with the two channels, :meth:`publish` until closed, an idempotent
    :meth:`close` and ``with`` support. A subclass frees its server or writer in :meth:`_release`
    (and closes the channels, :meth:`_close_channels`). The keywords here (``line_width`` in m)
    are the subclasses' ``**channels``.
    """

    def __init__(
        self,
        *,
        frame_id: str = "laser",
        scan_topic: str = "/scan",
        lines_topic: str = "/lines",
        line_width: float = 0.03,
    ) -> None:
        if not frame_id:
            raise ConfigError("foxglove frame_id must not be empty")
        if scan_topic == lines_topic:
            raise ConfigError(f"foxglove scan and lines topics are both {scan_topic!r}")
        fg = _foxglove()
        self._context = fg.Context()
        self._m = fg.messages
        self.frame_id = frame_id
        self.line_width = float(line_width)
        self._scan = fg.channels.LaserScanChannel(scan_topic, context=self._context)
        self._lines = fg.channels.SceneUpdateChannel(lines_topic, context=self._context)
        self._line_style = {
            "type": self._m.LinePrimitiveLineType.LineList,
            "thickness": self.line_width,
            "color": self._m.Color(r=1.0, g=0.2, b=0.2, a=1.0),
        }
        self._closed = False

    def publish(self, scan: Scan, lines: Sequence[Line], seq: int = 0) -> None:
        """Log one scan and its lines (``seq`` is not sent)."""
        if self._closed:
            raise RuntimeError(f"{type(self).__name__} is closed")
        m = self._m
        stamp = m.Timestamp.from_epoch_secs(scan.scan_time)
        log_time = _ns(scan.stamp)
        intensities = (
            np.zeros(0) if scan.intensities is None else np.asarray(scan.intensities, np.float64)
        )
        laser = m.LaserScan(
            timestamp=stamp,
            frame_id=self.frame_id,
            start_angle=float(scan.angle_min),
            end_angle=float(scan.angle_max),
            ranges=np.asarray(scan.ranges, dtype=np.float64),
            intensities=intensities,
        )
        self._scan.log(laser, log_time=log_time)
        ends = [end for line in lines for end in (line.start, line.end)]
        points = [m.Point3(x=float(x), y=float(y), z=0.0) for x, y in ends]
        primitives = [m.LinePrimitive(**self._line_style, points=points)] if points else []
        entity = m.SceneEntity(
            timestamp=stamp, frame_id=self.frame_id, id="lines", lines=primitives
        )
        self._lines.log(m.SceneUpdate(entities=[entity]), log_time=log_time)

    def _close_channels(self) -> None:
        self._scan.close()
        self._lines.close()

    def close(self) -> None:
        """Release the server or the file (idempotent)."""
        if self._closed:
            return
        self._closed = True
        self._release()

    def _release(self) -> None:
        raise NotImplementedError

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class FoxgloveOutput(_Sink):
    """A Foxglove websocket server showing the scan and the lines live.

    ``port=0`` lets the OS pick a free port (see :attr:`port`). The server starts in the
    constructor (it is the whole point of the object) and stops in :meth:`close`.
    """

    def __init__(
        self, host: str = "127.0.0.1", port: int = 0, *, name: str = "scanseg", **channels: Any
    ) -> None:
        if isinstance(port, bool) or not isinstance(port, int) or not 0 <= port <= 65535:
            raise ConfigError(f"foxglove port {port!r} must be an integer in 0..65535")
        fg = _foxglove()
        super().__init__(**channels)
        self.host = host
        try:
            self._server = fg.start_server(name=name, host=host, port=port, context=self._context)
        except Exception as exc:  # the SDK raises its own error types (e.g. address in use)
            self._close_channels()
            raise ConfigError(f"cannot start the Foxglove server on {host}:{port}: {exc}") from exc

    @property
    def port(self) -> int:
        """The TCP port the server listens on."""
        return int(self._server.port)

    @property
    def url(self) -> str:
        """``ws://host:port``, what the Foxglove app connects to."""
        return f"ws://{self.host}:{self.port}"

    def _release(self) -> None:
        """Stop the server."""
        self._close_channels()
        self._server.stop()


class McapRecorder(_Sink):
    """Writes scans and lines to an MCAP file (the same channels as :class:`FoxgloveOutput`).

    An existing file is an error unless ``overwrite``. ``compression`` is ``"zstd"`` (default),
    ``"lz4"`` or ``None``.
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        *,
        overwrite: bool = False,
        compression: str | None = "zstd",
        **channels: Any,
    ) -> None:
        fg = _foxglove()
        from foxglove.mcap import MCAPCompression, MCAPWriteOptions

        choices = {"zstd": MCAPCompression.Zstd, "lz4": MCAPCompression.Lz4, None: None}
        if compression not in choices:
            raise ConfigError(f"MCAP compression {compression!r} is not zstd, lz4 or None")
        self.path = os.fspath(path)
        if os.path.exists(self.path) and not overwrite:
            raise ConfigError(f"{self.path} exists; remove it or pass overwrite")
        super().__init__(**channels)
        self.count = 0
        try:
            self._writer = fg.open_mcap(
                self.path,
                allow_overwrite=overwrite,
                context=self._context,
                writer_options=MCAPWriteOptions(compression=choices[compression]),
            )
        except Exception as exc:  # foxglove's own error types: bad directory, permissions
            self._close_channels()
            raise ConfigError(f"cannot write MCAP file {self.path}: {exc}") from exc

    def publish(self, scan: Scan, lines: Sequence[Line], seq: int = 0) -> None:
        """Append one scan and its lines (``seq`` is not written)."""
        super().publish(scan, lines, seq)
        self.count += 1

    def _release(self) -> None:
        """Finish the file (summary, footer) and close it."""
        self._writer.close()
        self._close_channels()
