"""Optional libraries are imported lazily; without them a clear error names the extra."""

from __future__ import annotations

import sys

import pytest

from driver.captures import read_laser_scans
from driver.errors import CaptureError
from tests.driver.captures.test_mcap import _chunk, _message, write_mcap


def test_a_bag_without_rosbags_names_the_ros2_extra(tmp_path, monkeypatch):
    for name in ("rosbags", "rosbags.highlevel", "rosbags.typesys"):
        monkeypatch.setitem(sys.modules, name, None)
    path = tmp_path / "old.bag"
    path.write_bytes(b"#ROSBAG V2.0\n" + bytes(64))
    with pytest.raises(CaptureError, match=r"needs rosbags .*pip install 'scanseg\[ros2\]'"):
        list(read_laser_scans(path))


def test_a_compressed_mcap_chunk_without_lz4_names_the_mcap_extra(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "lz4", None)
    monkeypatch.setitem(sys.modules, "lz4.frame", None)
    chunk = bytearray(_chunk(_message(1, 0, b"{}")))
    chunk[9 + 28 : 9 + 32] = (3).to_bytes(4, "little")  # compression: "lz4" instead of ""
    chunk[9 + 32 : 9 + 32] = b"lz4"
    size = int.from_bytes(chunk[1:9], "little") + 3
    chunk[1:9] = size.to_bytes(8, "little")
    path = write_mcap(tmp_path / "lz4.mcap", bytes(chunk))
    with pytest.raises(CaptureError, match=r"lz4 need a decompressor .*scanseg\[mcap\]"):
        list(read_laser_scans(path))
