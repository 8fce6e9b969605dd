"""scanseg recordings: the bytes of a CoLa session with receive times, in a small binary format.

Format (version 1), all integers big-endian::

    header:  b"SCANSEG-REC 1 " + <JSON object, UTF-8, no newline> + b"\\n"
    records: repeated until the end of the file
        uint64  time_ns    host time the bytes were received (or sent), ns since the Unix epoch
        uint8   direction  b"D" = from the device (sensor -> host), b"C" = from the client
        uint32  length     number of bytes that follow
        bytes   data       the bytes exactly as read from / written to the link (one read or
                           write; they need not align with telegrams: a reader re-frames them)

The JSON header carries free-form metadata (``sensor``, ``dialect``, ``started`` ...). A file cut
short while recording ends in a partial record; :func:`read_recording` yields what is there with
``complete=False`` and stops.
"""

from __future__ import annotations

import json
import struct
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

from driver.errors import CaptureError

MAGIC = b"SCANSEG-REC 1 "
_REC = struct.Struct(">QcI")
#: direction byte -> name used by the capture readers
DIRECTIONS = {b"D": "device", b"C": "client"}
_DIRECTION_BYTES = {"device": b"D", "client": b"C"}
#: the largest record accepted when reading (a sanity bound against corrupt lengths)
MAX_RECORD = 16 << 20


@dataclass(frozen=True)
class RecordedChunk:
    """One record: ``time_ns`` (ns since the epoch), ``direction`` ("device" | "client"),
    ``data`` (the raw bytes), ``complete`` (False for a record cut short at the file end)."""

    time_ns: int
    direction: str
    data: bytes
    complete: bool = True

    @property
    def time_s(self) -> float:
        return self.time_ns / 1e9


class RecordingWriter:
    """Append records to a new recording file (a context manager).

    ``RecordingWriter(path, {"sensor": "tcp://..."})``; then ``write("device", data)`` per read
    from the sensor and ``write("client", data)`` per write to it.
    """

    def __init__(self, target: str | Path | IO[bytes], meta: dict[str, Any] | None = None) -> None:
        if isinstance(target, str | Path):
            self._file: IO[bytes] = open(target, "wb")  # noqa: SIM115 - closed in close()
            self._own = True
        else:
            self._file = target
            self._own = False
        header = dict(meta or {})
        header.setdefault("format", "scanseg-recording")
        header.setdefault("started_ns", time.time_ns())
        text = json.dumps(header, separators=(",", ":"), sort_keys=True)
        self._file.write(MAGIC + text.encode() + b"\n")
        self.records = 0
        self.bytes = 0

    def write(self, direction: str, data: bytes, time_ns: int | None = None) -> None:
        """Record ``data`` (from the ``"device"`` or from the ``"client"``) at ``time_ns``."""
        d = _DIRECTION_BYTES.get(direction)
        if d is None:
            raise ValueError(f"direction must be 'device' or 'client', not {direction!r}")
        t = time.time_ns() if time_ns is None else time_ns
        self._file.write(_REC.pack(t, d, len(data)))
        self._file.write(data)
        self.records += 1
        self.bytes += len(data)

    def flush(self) -> None:
        self._file.flush()

    def close(self) -> None:
        if self._own:
            self._file.close()
        else:
            self._file.flush()

    def __enter__(self) -> RecordingWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def is_recording(head: bytes) -> bool:
    """Whether the first bytes of a file are a recording header."""
    return head.startswith(MAGIC)


def _open(path: str | Path) -> IO[bytes]:
    try:
        return open(path, "rb")
    except OSError as exc:
        raise CaptureError(f"{path}: cannot open: {exc.strerror or exc}") from exc


def read_header(path: str | Path) -> dict[str, Any]:
    """The JSON metadata of a recording."""
    with _open(path) as f:
        return _header(f, path)


def _header(f: IO[bytes], path: str | Path) -> dict[str, Any]:
    line = f.readline(1 << 20)
    if not line.startswith(MAGIC) or not line.endswith(b"\n"):
        raise CaptureError(f"{path}: not a scanseg recording (bad header line)")
    try:
        meta = json.loads(line[len(MAGIC) : -1])
    except ValueError as exc:
        raise CaptureError(f"{path}: recording header is not JSON: {exc}") from exc
    if not isinstance(meta, dict):
        raise CaptureError(f"{path}: recording header is not a JSON object")
    return meta


def read_recording(path: str | Path) -> Iterator[RecordedChunk]:
    """The records of a recording, in file order."""
    with _open(path) as f:
        _header(f, path)
        while True:
            head = f.read(_REC.size)
            if not head:
                return
            if len(head) < _REC.size:
                yield RecordedChunk(0, "device", b"", complete=False)
                return
            t, d, n = _REC.unpack(head)
            direction = DIRECTIONS.get(d)
            if direction is None or n > MAX_RECORD:
                raise CaptureError(
                    f"{path}: corrupt record at byte {f.tell() - _REC.size} "
                    f"(direction {d!r}, length {n})"
                )
            data = f.read(n)
            if len(data) < n:
                yield RecordedChunk(t, direction, data, complete=False)
                return
            yield RecordedChunk(t, direction, data)
