"""``scanseg segment`` and ``scanseg plot`` on users' files: CARMEN logs, JSON, arrays, ROS 2
bags; csv output, strips and videos, and a file without scans as an error (exit 1)."""

from __future__ import annotations

import csv
import io
import json
import math
from pathlib import Path

import numpy as np
import pytest

from service.cli.main import main
from service.cli.segment import CSV_COLUMNS
from tests.driver.captures.scenes import room_ranges, write_carmen

GIF_SIGNATURE = b"GIF89a"
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def test_segment_carmen_log_as_csv(tmp_path, capsys):
    log = write_carmen(tmp_path / "radish.log.gz", 6, 361)
    assert main(["segment", str(log), "--format", "csv"]) == 0
    out, err = capsys.readouterr()
    rows = list(csv.DictReader(io.StringIO(out)))
    assert tuple(rows[0]) == CSV_COLUMNS
    assert {r["scan"] for r in rows} == {str(k) for k in range(6)}
    per_scan = [sum(r["scan"] == str(k) for r in rows) for k in range(6)]
    assert min(per_scan) >= 3  # the room's walls in front of the sensor
    assert float(rows[0]["stamp"]) == pytest.approx(1000.0)
    assert float(rows[0]["length"]) > 0.5
    assert "6 scans (CARMEN log (FLASER))" in err and "scans/s" in err
    # jsonl carries the laser pose the log gives with each scan (world frame: m, m, rad)
    assert main(["segment", str(log), "--format", "jsonl"]) == 0
    scans = [json.loads(x) for x in capsys.readouterr().out.splitlines()]
    assert len(scans) == 6 and all(s["pose"] == [1.0, 2.0, 0.1] for s in scans)
    assert len(scans[0]["lines"]) == per_scan[0]


def test_segment_kam3k_json_as_jsonl_and_step(tmp_path, capsys):
    bearings = np.linspace(-3 * math.pi / 4, 3 * math.pi / 4, 541)
    path = tmp_path / "scan.json"
    path.write_text(
        json.dumps({"ranges": room_ranges(bearings).tolist(), "bearings": bearings.tolist()})
    )
    assert main(["segment", str(path), "--format", "jsonl"]) == 0
    (row,) = [json.loads(x) for x in capsys.readouterr().out.splitlines()]
    assert row["scan"] == 0 and row["beams"] == 541 and row["stamp"] is None
    assert row["pose"] is None  # the file logs none
    assert len(row["lines"]) >= 3
    assert main(["segment", str(path), "--step", "1"]) == 0
    assert capsys.readouterr().out.startswith("scan 0: 271 beams, ")


def test_segment_npy_needs_the_angle_range(tmp_path, capsys):
    angles = np.linspace(-math.pi / 2, math.pi / 2, 181)
    np.save(tmp_path / "r.npy", np.stack([room_ranges(angles)] * 2))
    assert main(["segment", str(tmp_path / "r.npy")]) == 1
    assert "--angle-min DEG --angle-max DEG" in capsys.readouterr().err
    assert main(["segment", str(tmp_path / "r.npy"), "--angle-min", "-90"]) == 2
    assert "both --angle-min and --angle-max" in capsys.readouterr().err
    argv = ["segment", str(tmp_path / "r.npy"), "--angle-min", "-90", "--angle-max", "90"]
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert out.count("scan ") == 2 and "181 beams" in out


def test_segment_a_file_without_scans_fails(tmp_path, capsys):
    notes = tmp_path / "notes.txt"
    notes.write_text("meeting notes\nnothing to see\n")
    assert main(["segment", str(notes)]) == 1
    err = capsys.readouterr().err
    assert err.startswith(f"error: {notes}: no laser scans")
    assert "ROS 1 bag" in err and "CARMEN log" in err and "MCAP" in err


def test_segment_ros2_bag_topic(tmp_path, capsys):
    pytest.importorskip("rosbags")
    from rosbags.rosbag2 import StoragePlugin

    from tests.driver.captures.test_rosbag import write_ros2

    bag = write_ros2(tmp_path / "bag", StoragePlugin.MCAP)
    assert main(["segment", str(bag), "--topic", "/rear/scan", "--format", "jsonl"]) == 0
    out, err = capsys.readouterr()
    rows = [json.loads(x) for x in out.splitlines()]
    assert len(rows) == 4 and all(r["beams"] == 181 for r in rows)
    assert "4 scans (ROS 2 bag (MCAP))" in err
    assert main(["segment", str(bag), "--topic", "/nope"]) == 1
    assert "LaserScan topics: /rear/scan, /scan" in capsys.readouterr().err


def _png_size(path: Path) -> tuple[int, int]:
    data = path.read_bytes()
    assert data[:8] == PNG_SIGNATURE
    return int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")


def test_plot_scan_strip_and_video_of_a_carmen_log(tmp_path, capsys):
    pytest.importorskip("matplotlib")
    log = write_carmen(tmp_path / "log.txt", 12, 180)
    one = tmp_path / "one.png"
    assert main(["plot", str(log), "--scan", "-1", "--out", str(one), "--dpi", "50"]) == 0
    assert capsys.readouterr().out.startswith(f"wrote {one}: scan -1, 180 beams, ")
    assert _png_size(one) == (400, 400)
    strip = tmp_path / "strip.png"
    assert main(["plot", str(log), "--scans", "0:12:3", "--out", str(strip), "--dpi", "50"]) == 0
    assert capsys.readouterr().out.startswith(f"wrote {strip}: 4 scans (0..9)")
    width, height = _png_size(strip)
    assert width == 4 * 160 and height > 150  # four panels in a row
    gif = tmp_path / "scans.gif"
    assert main(["plot", str(log), "--scans", "2:5", "--video", str(gif), "--dpi", "40"]) == 0
    assert capsys.readouterr().out.startswith(f"wrote {gif}: 3 frames at 10 fps")
    assert gif.read_bytes()[:6] == GIF_SIGNATURE
    from PIL import Image

    with Image.open(gif) as im:
        assert im.n_frames == 3


def test_plot_usage_errors(tmp_path, capsys):
    pytest.importorskip("matplotlib")
    log = write_carmen(tmp_path / "log.txt", 3, 180)
    assert main(["plot", str(log)]) == 2
    assert "give --out PNG, --video FILE, or both" in capsys.readouterr().err
    assert main(["plot", str(log), "--scans", "a:b", "--out", str(tmp_path / "x.png")]) == 2
    assert "--scans 'a:b'" in capsys.readouterr().err
    assert main(["plot", str(log), "--scans", "5:9", "--out", str(tmp_path / "x.png")]) == 2
    assert "no scans" in capsys.readouterr().err
    assert main(["plot", str(log), "--video", str(tmp_path / "x.avi")]) == 2
    assert "write a .gif" in capsys.readouterr().err
    assert not (tmp_path / "x.png").exists()
