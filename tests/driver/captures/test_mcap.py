"""MCAP: our own ``record --mcap`` files (foxglove.LaserScan, protobuf, zstd/lz4 chunks), JSON
channels, damaged chunks and truncated files (written here record by record)."""

from __future__ import annotations

import json
import math
import struct
import zlib
from pathlib import Path

import numpy as np
import pytest

from driver.captures import ScanReadStats, detect_scan_format, read_laser_scans
from driver.captures.mcap import MAGIC
from driver.errors import CaptureError
from driver.scan import Scan
from tests.driver.captures.scenes import room_ranges

N = 271
INC = math.radians(1.0)
ANGLE_MIN = -math.radians(135)


def scan(k: int) -> Scan:
    ranges = room_ranges(ANGLE_MIN + INC * np.arange(N)).astype(np.float32)
    ranges[k] = np.nan
    t = 1_700_000_000.0 + 0.02 * k
    return Scan(
        ranges,
        ANGLE_MIN,
        INC,
        t + 0.001,
        t,
        1e-4,
        0.02,
        0,
        k,
        k,
        intensities=np.full(N, 7.0, dtype=np.float32),
    )


@pytest.mark.parametrize("compression", ["zstd", "lz4", None])
def test_our_recorder_files_read_back(tmp_path, compression):
    pytest.importorskip("foxglove")
    from segmenter import make_segmenter
    from service.foxglove import McapRecorder

    seg = make_segmenter("hybrid")
    scans = [scan(k) for k in range(5)]
    path = tmp_path / "rec.mcap"
    with McapRecorder(path, compression=compression) as rec:
        for s in scans:
            rec.publish(s, seg(s.ranges, s.angles))
    assert detect_scan_format(path) == "mcap"
    stats = ScanReadStats()
    back = list(read_laser_scans(path, stats=stats))
    assert stats.format == "MCAP" and stats.skipped == 0 and len(back) == 5
    for s, b in zip(scans, back, strict=True):
        assert b.source == "/scan" and b.stamp == pytest.approx(s.scan_time, abs=1e-6)
        np.testing.assert_allclose(b.angles, s.angles, atol=1e-12)
        np.testing.assert_array_equal(b.ranges, s.ranges)  # NaN where there was no echo
        assert b.intensities is not None and (b.intensities == 7.0).all()


# --- MCAP written record by record ----------------------------------------------------------


def _s(text: str) -> bytes:
    return struct.pack("<I", len(text)) + text.encode()


def _record(op: int, body: bytes) -> bytes:
    return struct.pack("<BQ", op, len(body)) + body


def _schema(sid: int, name: str, encoding: str) -> bytes:
    return _record(0x03, struct.pack("<H", sid) + _s(name) + _s(encoding) + _s(""))


def _channel(cid: int, sid: int, topic: str, encoding: str) -> bytes:
    return _record(0x04, struct.pack("<HH", cid, sid) + _s(topic) + _s(encoding) + b"\0" * 4)


def _message(cid: int, t_ns: int, data: bytes) -> bytes:
    return _record(0x05, struct.pack("<HIQQ", cid, 0, t_ns, t_ns) + data)


def _chunk(records: bytes, *, crc: int | None = None) -> bytes:
    body = struct.pack("<QQQI", 0, 0, len(records), zlib.crc32(records) if crc is None else crc)
    return _record(0x06, body + _s("") + struct.pack("<Q", len(records)) + records)


def _fg_json(k: int) -> bytes:
    ranges = [float(r) for r in room_ranges(ANGLE_MIN + INC * np.arange(N))]
    return json.dumps(
        {
            "timestamp": {"sec": 50 + k, "nsec": 250_000_000},
            "frame_id": "laser",
            "start_angle": ANGLE_MIN,
            "end_angle": ANGLE_MIN + INC * (N - 1),
            "ranges": ranges,
            "intensities": [],
        }
    ).encode()


def write_mcap(path: Path, *chunks: bytes, end: bool = True) -> Path:
    header = _record(0x01, _s("") + _s("scanseg tests"))
    meta = _schema(1, "foxglove.LaserScan", "jsonschema") + _channel(1, 1, "/laser", "json")
    meta += _schema(2, "foxglove.SceneUpdate", "jsonschema") + _channel(2, 2, "/lines", "json")
    tail = _record(0x0F, b"\0" * 4) + _record(0x02, b"\0" * 20) + MAGIC if end else b""
    path.write_bytes(MAGIC + header + meta + b"".join(chunks) + tail)
    return path


def test_json_channels_and_a_damaged_chunk_is_skipped(tmp_path):
    good = [_chunk(_message(1, k, _fg_json(k)) + _message(2, k, b"{}")) for k in range(4)]
    bad_crc = _chunk(_message(1, 9, _fg_json(9)), crc=12345)
    bad_msg = _chunk(_message(1, 10, b'{"ranges": [1, 2'))
    path = write_mcap(tmp_path / "j.mcap", good[0], bad_crc, good[1], bad_msg, *good[2:])
    stats = ScanReadStats()
    scans = list(read_laser_scans(path, stats=stats))
    assert [s.stamp for s in scans] == pytest.approx([50.25, 51.25, 52.25, 53.25])
    assert stats.skipped == 2
    assert "wrong size or CRC" in stats.reasons[0] and "does not decode" in stats.reasons[1]
    assert scans[0].n_beams == N and scans[0].step == pytest.approx(INC)


def test_a_truncated_file_keeps_what_came_before(tmp_path):
    chunks = [_chunk(_message(1, k, _fg_json(k))) for k in range(3)]
    path = write_mcap(tmp_path / "t.mcap", *chunks, end=False)
    data = path.read_bytes()
    path.write_bytes(data[: len(data) - 100])  # the last chunk cut short
    stats = ScanReadStats()
    assert len(list(read_laser_scans(path, stats=stats))) == 2
    assert stats.skipped == 1 and "runs past the end of the file" in stats.reasons[0]


def test_topic_and_files_without_laserscans(tmp_path):
    path = write_mcap(tmp_path / "j.mcap", _chunk(_message(1, 0, _fg_json(0))))
    assert len(list(read_laser_scans(path, topic="/laser"))) == 1
    with pytest.raises(CaptureError, match="--topic /lines: not a LaserScan channel"):
        list(read_laser_scans(path, topic="/lines"))
    header = _record(0x01, _s("") + _s("x"))
    other = tmp_path / "other.mcap"
    other.write_bytes(
        MAGIC
        + header
        + _schema(1, "foxglove.Log", "jsonschema")
        + _channel(1, 1, "/log", "json")
        + MAGIC
    )
    with pytest.raises(CaptureError, match=r"no foxglove.LaserScan .* \(channels: /log"):
        list(read_laser_scans(other))
