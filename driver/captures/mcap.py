"""MCAP files: ``foxglove.LaserScan`` (protobuf or JSON; what ``scanseg record --mcap`` writes)
and ``sensor_msgs/msg/LaserScan`` (CDR, a ROS 2 bag's storage file without its directory).

The container is read here, record by record (MCAP spec: 8-byte magic, then records of opcode
u8, length u64 LE, content; strings and byte arrays u32-length prefixed, little-endian):
Schema (0x03), Channel (0x04) and Message (0x05) records, also inside Chunk (0x06) records,
which are decompressed (``zstd`` or ``lz4``; the ``[mcap]`` extra) and CRC-checked. A chunk that
does not decompress or fails its CRC, or a message that does not decode, is skipped and counted;
reading goes on with the next record. Reading stops at Data End (0x0F) or a record that runs
past the end of the file (counted: a truncated file).

Why not the ``mcap`` package: it stops at the first damaged chunk, and it needs protobuf (another
extra) for foxglove's messages, where one fixed, public schema needs ~30 lines of wire decoding.

``foxglove.LaserScan`` (field numbers from the schema foxglove's SDK writes): 1 ``timestamp``
(``google.protobuf.Timestamp``: 1 seconds, 2 nanos), 2 ``frame_id``, 3 ``pose``, 4 ``start_angle``
and 5 ``end_angle`` (double, rad), 6 ``ranges`` and 7 ``intensities`` (packed doubles); beam
``i`` is at ``start + i * (end - start) / (N - 1)``. Its ranges carry no limits: only
non-finite and non-positive ranges become NaN. ``stamp``: the message timestamp, s.
"""

from __future__ import annotations

import contextlib
import json
import mmap
import struct
import zlib
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from driver.captures.base import LaserScan, ScanReadStats, clean_ranges, spanned_angles
from driver.errors import CaptureError

MAGIC = b"\x89MCAP0\r\n"
FOXGLOVE_LASERSCAN = "foxglove.LaserScan"
ROS2_LASERSCAN = "sensor_msgs/msg/LaserScan"
MCAP_EXTRA_HINT = "install the MCAP extra: pip install 'scanseg[mcap]'"

_U16 = struct.Struct("<H")
_U32 = struct.Struct("<I")
_U64 = struct.Struct("<Q")
_RECORD = struct.Struct("<BQ")
_MESSAGE = struct.Struct("<HIQQ")
_CHUNK = struct.Struct("<QQQI")


@dataclass(frozen=True)
class Channel:
    """An MCAP channel: its topic, message encoding and schema (name, encoding)."""

    topic: str
    message_encoding: str
    schema_name: str
    schema_encoding: str


def _string(buf: memoryview, pos: int) -> tuple[str, int]:
    (n,) = _U32.unpack_from(buf, pos)
    end = pos + 4 + n
    if end > len(buf):
        raise ValueError("a string runs past its record")
    return bytes(buf[pos + 4 : end]).decode("utf-8"), end


def _decompressor(compression: str) -> Callable[[bytes], bytes]:
    """The decompress function of an MCAP chunk compression; a CaptureError naming the extra."""
    if compression == "":
        return bytes
    try:
        if compression == "zstd":
            try:
                from compression import zstd  # type: ignore[import-not-found]  # Python >= 3.14
            except ImportError:
                from backports import zstd  # type: ignore[import-not-found,no-redef]
            return zstd.decompress  # type: ignore[no-any-return]
        if compression == "lz4":
            import lz4.frame  # type: ignore[import-not-found,import-untyped]

            return lz4.frame.decompress  # type: ignore[no-any-return]
    except ImportError as exc:
        raise CaptureError(
            f"MCAP chunks compressed with {compression} need a decompressor ({exc}); "
            f"{MCAP_EXTRA_HINT}"
        ) from exc
    raise CaptureError(f"MCAP chunk compression {compression!r} is not zstd, lz4 or none")


# --- foxglove.LaserScan protobuf ---------------------------------------------------------------


def _varint(buf: memoryview, pos: int) -> tuple[int, int]:
    shift = value = 0
    while True:
        if pos >= len(buf) or shift > 63:
            raise ValueError("a truncated varint")
        b = buf[pos]
        pos += 1
        value |= (b & 0x7F) << shift
        if not b & 0x80:
            return value, pos
        shift += 7


def protobuf_fields(buf: memoryview) -> Iterator[tuple[int, int, Any]]:
    """``(field, wire type, value)`` of one protobuf message: varints as int, fixed64 as 8
    bytes, length-delimited as a memoryview, fixed32 as 4 bytes. ``ValueError`` when the bytes
    are not a protobuf message (field 0, a bad wire type, a field past the end)."""
    pos, n = 0, len(buf)
    while pos < n:
        key, pos = _varint(buf, pos)
        wire = key & 7
        if key >> 3 == 0:
            raise ValueError("protobuf field number 0")
        if wire == 0:
            value, pos = _varint(buf, pos)
        elif wire == 1:
            value, pos = buf[pos : pos + 8], pos + 8
        elif wire == 2:
            size, pos = _varint(buf, pos)
            value, pos = buf[pos : pos + size], pos + size
        elif wire == 5:
            value, pos = buf[pos : pos + 4], pos + 4
        else:
            raise ValueError(f"protobuf wire type {wire} is not valid here")
        if pos > n:
            raise ValueError("a protobuf field runs past the message")
        yield key >> 3, wire, value


def decode_foxglove_protobuf(data: bytes | memoryview) -> dict[str, Any]:
    """``stamp`` s, ``start_angle`` / ``end_angle`` rad, ``ranges`` / ``intensities`` ``(N,)``
    float64 of one protobuf ``foxglove.LaserScan``."""
    out: dict[str, Any] = {"stamp": None, "start_angle": 0.0, "end_angle": 0.0}
    ranges: list[np.ndarray] = []
    intensities: list[np.ndarray] = []
    for num, wire, value in protobuf_fields(memoryview(data)):
        if num == 1 and wire == 2:
            sec = nanos = 0
            for n2, w2, v2 in protobuf_fields(value):
                if n2 == 1 and w2 == 0:
                    sec = v2 - (1 << 64) if v2 >= 1 << 63 else v2
                elif n2 == 2 and w2 == 0:
                    nanos = v2
            out["stamp"] = sec + nanos * 1e-9
        elif num in (4, 5) and wire == 1:
            out["start_angle" if num == 4 else "end_angle"] = struct.unpack("<d", value)[0]
        elif num in (6, 7):  # one double (wire 1) or packed doubles (wire 2)
            if wire not in (1, 2):
                raise ValueError(f"field {num} with wire type {wire}")
            if len(value) % 8:
                raise ValueError("packed doubles whose length is not a multiple of 8")
            (ranges if num == 6 else intensities).append(np.frombuffer(value, dtype="<f8"))
    out["ranges"] = np.concatenate(ranges) if ranges else np.zeros(0)
    out["intensities"] = np.concatenate(intensities) if intensities else np.zeros(0)
    return out


def decode_foxglove_json(data: bytes | memoryview) -> dict[str, Any]:
    """The same fields from a JSON-encoded ``foxglove.LaserScan``."""
    doc = json.loads(bytes(data))
    ts = doc.get("timestamp") or {}
    stamp = None
    if isinstance(ts, dict) and ("sec" in ts or "nsec" in ts):
        stamp = float(ts.get("sec", 0)) + float(ts.get("nsec", 0)) * 1e-9
    return {
        "stamp": stamp,
        "start_angle": float(doc["start_angle"]),
        "end_angle": float(doc["end_angle"]),
        "ranges": np.asarray(doc["ranges"], dtype=np.float64),
        "intensities": np.asarray(doc.get("intensities") or [], dtype=np.float64),
    }


_FOXGLOVE_DECODERS = {"protobuf": decode_foxglove_protobuf, "json": decode_foxglove_json}


def _foxglove_scan(fields: dict[str, Any], topic: str) -> LaserScan | None:
    ranges = clean_ranges(fields["ranges"])
    if ranges.size == 0:
        return None
    inten = fields["intensities"]
    return LaserScan(
        ranges,
        spanned_angles(fields["start_angle"], fields["end_angle"], ranges.shape[0]),
        fields["stamp"],
        inten.astype(np.float32) if inten.shape == ranges.shape else None,
        topic,
    )


# --- the container --------------------------------------------------------------------------------


class _McapScans:
    """One read of an MCAP file: channels as they appear, LaserScans out, damage counted."""

    def __init__(self, stats: ScanReadStats, topic: str | None) -> None:
        self.stats = stats
        self.topic = topic
        self.schemas: dict[int, tuple[str, str]] = {}
        self.channels: dict[int, Channel] = {}
        self.laser_topics: set[str] = set()
        self._ros2: Any = None

    def records(self, buf: memoryview, pos: int, *, top: bool) -> Iterator[LaserScan]:
        n = len(buf)
        while pos + 9 <= n:
            op, length = _RECORD.unpack_from(buf, pos)
            start = pos + 9
            end = start + length
            if end > n:
                where = "file" if top else "chunk"
                self.stats.skip(f"a record at byte {pos} runs past the end of the {where}")
                return
            body = buf[start:end]
            pos = end
            try:
                if op == 0x03:
                    self._schema(body)
                elif op == 0x04:
                    self._channel(body)
                elif op == 0x05:
                    scan = self._message(body)
                    if scan is not None:
                        yield scan
                elif op == 0x06 and top:
                    yield from self._chunk(body, start)
                elif op == 0x0F and top:  # Data End: the summary repeats what we have seen
                    return
            except (ValueError, KeyError, UnicodeDecodeError, struct.error) as exc:
                self.stats.skip(f"record 0x{op:02x} at byte {start - 9}: {exc}")

    def _schema(self, body: memoryview) -> None:
        (sid,) = _U16.unpack_from(body, 0)
        name, p = _string(body, 2)
        encoding, _p = _string(body, p)
        self.schemas[sid] = (name, encoding)

    def _channel(self, body: memoryview) -> None:
        cid, sid = struct.unpack_from("<HH", body, 0)
        topic, p = _string(body, 4)
        encoding, _p = _string(body, p)
        name, schema_encoding = self.schemas.get(sid, ("", ""))
        ch = Channel(topic, encoding, name, schema_encoding)
        self.channels[cid] = ch
        if self._decoder(ch) is not None:
            self.laser_topics.add(topic)

    def _decoder(self, ch: Channel) -> Callable[[memoryview], LaserScan | None] | None:
        decode = _FOXGLOVE_DECODERS.get(ch.message_encoding)
        if ch.schema_name == FOXGLOVE_LASERSCAN and decode is not None:
            return lambda data: _foxglove_scan(decode(data), ch.topic)
        ros2 = ch.schema_name in (ROS2_LASERSCAN, "sensor_msgs/LaserScan")
        if ros2 and ch.message_encoding == "cdr":
            return lambda data: self._cdr_scan(data, ch.topic)
        return None

    def _cdr_scan(self, data: memoryview, topic: str) -> LaserScan | None:
        from driver.captures.rosbag import laser_scan_of_message, rosbags_module

        if self._ros2 is None:
            rb = rosbags_module("ROS 2 LaserScans in MCAP")
            self._ros2 = rb.typesys.get_typestore(rb.typesys.Stores.ROS2_HUMBLE)
        msg = self._ros2.deserialize_cdr(bytes(data), ROS2_LASERSCAN)
        return laser_scan_of_message(msg, topic)

    def _message(self, body: memoryview) -> LaserScan | None:
        cid, _seq, _log, _pub = _MESSAGE.unpack_from(body, 0)
        ch = self.channels.get(cid)
        if ch is None or (self.topic is not None and ch.topic != self.topic):
            return None
        decode = self._decoder(ch)
        if decode is None:
            return None
        try:
            scan = decode(body[_MESSAGE.size :])
        except CaptureError:
            raise
        except Exception as exc:  # a damaged message of any kind is skipped
            self.stats.skip(f"{ch.topic}: a message that does not decode ({exc})")
            return None
        if scan is None:
            self.stats.skip(f"{ch.topic}: a LaserScan with no ranges")
        return scan

    def _chunk(self, body: memoryview, start: int) -> Iterator[LaserScan]:
        _t0, _t1, size, crc = _CHUNK.unpack_from(body, 0)
        compression, p = _string(body, _CHUNK.size)
        (clen,) = _U64.unpack_from(body, p)
        data = bytes(body[p + 8 : p + 8 + clen])
        try:
            raw = _decompressor(compression)(data)
        except CaptureError:
            raise
        except Exception as exc:  # zstd and lz4 raise their own error types
            self.stats.skip(f"chunk at byte {start - 9}: does not decompress ({exc})")
            return
        if len(raw) != size or (crc and zlib.crc32(raw) != crc):
            self.stats.skip(f"chunk at byte {start - 9}: wrong size or CRC")
            return
        yield from self.records(memoryview(raw), 0, top=False)


def read_mcap_scans(
    path: Path, stats: ScanReadStats, topic: str | None = None
) -> Iterator[LaserScan]:
    """The LaserScans of an MCAP file, in file order (see the module docstring)."""
    stats.format = "MCAP"
    try:
        with path.open("rb") as f:
            data = mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ)  # no copy of a large file
    except (OSError, ValueError) as exc:
        raise CaptureError(f"{path}: cannot read: {exc}") from exc
    reader = _McapScans(stats, topic)
    view = memoryview(data)
    try:
        if view[:8] != MAGIC:
            raise CaptureError(f"{path}: not an MCAP file (no MCAP magic)")
        yield from reader.records(view, 8, top=True)
    finally:
        view.release()
        with contextlib.suppress(BufferError):  # views still held by an exception's traceback:
            data.close()  # then the map is closed when they are collected
    if topic is not None and topic not in reader.laser_topics:
        have = ", ".join(sorted(reader.laser_topics)) or "none"
        raise CaptureError(f"{path}: --topic {topic}: not a LaserScan channel (LaserScan: {have})")
    if not reader.laser_topics:
        chans = reader.channels.values()
        seen = ", ".join(
            sorted(f"{c.topic} ({c.schema_name or c.message_encoding})" for c in chans)
        )
        raise CaptureError(
            f"{path}: read as MCAP: no foxglove.LaserScan or sensor_msgs/msg/LaserScan channel "
            f"(channels: {seen or 'none'})"
        )
