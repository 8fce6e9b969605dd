"""JSON, JSON lines and numpy arrays of ranges; and what a file without scans says."""

from __future__ import annotations

import gzip
import json
import math

import numpy as np
import pytest

from driver.captures import ScanReadStats, detect_scan_format, read_laser_scans
from driver.errors import CaptureError
from tests.driver.captures.scenes import room_ranges

KAM3K_ANGLES = np.linspace(-3 * math.pi / 4, 3 * math.pi / 4, 541)


def test_kam3k_sample_scan_with_bearings(tmp_path):
    # kam3k/laser_line_extraction's sample scans: JSON in a .txt file, {"ranges": [...],
    # "bearings": [...]}, 541 beams over +-135 deg, 0.0 where there was no echo
    ranges = room_ranges(KAM3K_ANGLES)
    ranges[49:56] = 0.0
    path = tmp_path / "laser_scan_1.txt"
    path.write_text(json.dumps({"ranges": ranges.tolist(), "bearings": KAM3K_ANGLES.tolist()}))
    assert detect_scan_format(path) == "json"
    stats = ScanReadStats()
    (s,) = read_laser_scans(path, stats=stats)
    assert stats.format == "JSON" and s.n_beams == 541 and s.stamp is None
    assert s.ranges.dtype == np.float32 and s.angles.dtype == np.float64
    np.testing.assert_allclose(s.angles, KAM3K_ANGLES)
    assert np.isnan(s.ranges[49:56]).all()
    np.testing.assert_allclose(s.ranges[56:], ranges[56:], rtol=1e-6)


def test_json_list_of_laserscan_fields_with_limits_and_header_stamps(tmp_path):
    n = 811
    inc = math.radians(1 / 3)
    ranges = room_ranges(-math.radians(135) + inc * np.arange(n))
    ranges[5], ranges[6] = 0.01, 99.0  # below range_min, beyond range_max
    docs = [
        {
            "header": {"stamp": {"sec": 10 + k, "nanosec": 500_000_000}},
            "angle_min": -math.radians(135),
            "angle_increment": inc,
            "range_min": 0.05,
            "range_max": 25.0,
            "ranges": [None if k == 1 and i == 0 else float(r) for i, r in enumerate(ranges)],
            "intensities": list(range(n)),
        }
        for k in range(3)
    ]
    path = tmp_path / "scans.json.gz"
    path.write_bytes(gzip.compress(json.dumps([*docs, {"no": "ranges"}]).encode()))
    stats = ScanReadStats()
    scans = list(read_laser_scans(path, stats=stats))
    assert len(scans) == 3 and stats.skipped == 1 and "item 3" in stats.reasons[0]
    assert [s.stamp for s in scans] == pytest.approx([10.5, 11.5, 12.5])
    s = scans[1]
    assert s.n_beams == n and s.step == pytest.approx(inc)
    assert np.isnan(s.ranges[[0, 5, 6]]).all() and np.isfinite(s.ranges[7:]).all()
    assert s.intensities is not None and s.intensities[3] == 3.0


def test_json_lines_with_a_damaged_line(tmp_path):
    angles = np.linspace(-math.pi / 2, math.pi / 2, 181)
    row = {
        "ranges": room_ranges(angles).tolist(),
        "angle_min": -math.pi / 2,
        "angle_max": math.pi / 2,
        "stamp": 3.25,
    }
    text = json.dumps(row) + "\n" + '{"ranges": [1, 2,\n' + "\n" + json.dumps(row) + "\n"
    path = tmp_path / "scans.jsonl"
    path.write_text(text)
    stats = ScanReadStats()
    scans = list(read_laser_scans(path, stats=stats))
    assert stats.format == "JSON lines" and len(scans) == 2 and stats.skipped == 1
    assert "line 2" in stats.reasons[0]
    np.testing.assert_allclose(scans[1].angles, angles)
    assert scans[1].stamp == 3.25


def test_json_without_angles_needs_the_angle_range(tmp_path):
    path = tmp_path / "bare.json"
    path.write_text(json.dumps({"ranges": [1.0, 2.0, 3.0]}))
    with pytest.raises(CaptureError, match=r"no beam angles.*--angle-min DEG --angle-max DEG"):
        list(read_laser_scans(path))
    (s,) = read_laser_scans(path, angles=(-0.1, 0.1))
    np.testing.assert_allclose(s.angles, [-0.1, 0.0, 0.1])


def test_npy_one_and_many_scans(tmp_path):
    angles = np.linspace(-math.pi / 2, math.pi / 2, 361)
    one = room_ranges(angles).astype(np.float32)
    np.save(tmp_path / "one.npy", one)
    with pytest.raises(CaptureError, match=r"one.npy: read as .npy array: no beam angles"):
        list(read_laser_scans(tmp_path / "one.npy"))
    (s,) = read_laser_scans(tmp_path / "one.npy", angles=(-math.pi / 2, math.pi / 2))
    np.testing.assert_allclose(s.angles, angles)
    np.testing.assert_array_equal(s.ranges, one)
    many = np.stack([one, one * 0.5, np.zeros_like(one)])
    np.save(tmp_path / "many.npy", many)
    scans = list(read_laser_scans(tmp_path / "many.npy", angles=(-math.pi / 2, math.pi / 2)))
    assert len(scans) == 3 and np.isnan(scans[2].ranges).all()  # 0 = no echo


def test_npz_with_angles_stamps_and_intensities(tmp_path):
    angles = np.linspace(-2.0, 2.0, 1081)
    ranges = np.stack([room_ranges(angles)] * 4)
    path = tmp_path / "scans.npz"
    np.savez(
        path,
        ranges=ranges,
        angles=angles,
        stamps=np.arange(4) * 0.025,
        intensities=np.ones_like(ranges),
    )
    assert detect_scan_format(path) == "npy"
    stats = ScanReadStats()
    scans = list(read_laser_scans(path, stats=stats))
    assert stats.format == ".npz arrays" and len(scans) == 4
    assert scans[3].stamp == pytest.approx(0.075) and scans[0].intensities is not None
    np.savez(tmp_path / "minmax.npz", ranges=ranges[0], angle_min=-1.0, angle_max=1.0)
    (s,) = read_laser_scans(tmp_path / "minmax.npz")
    assert s.angles[0] == -1.0 and s.angles[-1] == pytest.approx(1.0)
    np.savez(tmp_path / "other.npz", a=ranges, b=angles)
    with pytest.raises(CaptureError, match="no 'ranges' array \\(it has a, b\\)"):
        list(read_laser_scans(tmp_path / "other.npz"))


def test_a_text_file_without_scans_is_an_error_naming_the_formats(tmp_path):
    path = tmp_path / "notes.txt"
    path.write_text("shopping list: bread, milk\n")
    with pytest.raises(CaptureError) as err:
        list(read_laser_scans(path))
    msg = str(err.value)
    assert msg.startswith(f"{path}: no laser scans: read as CoLa raw")
    for name in ("ROS 1 bag", "ROS 2 bag", "MCAP", "CARMEN log", "JSON", ".npy"):
        assert name in msg
    (tmp_path / "empty").write_bytes(b"")
    with pytest.raises(CaptureError, match="the file is empty"):
        list(read_laser_scans(tmp_path / "empty"))
    with pytest.raises(CaptureError, match="no such file"):
        list(read_laser_scans(tmp_path / "missing.bag"))
    with pytest.raises(CaptureError, match=r"without metadata\.yaml"):
        list(read_laser_scans(tmp_path))
    with pytest.raises(CaptureError, match="--topic is for ROS bags"):
        list(read_laser_scans(path, topic="/scan"))


def test_broken_json_names_the_file_and_the_format(tmp_path):
    path = tmp_path / "broken.json"
    path.write_text('{"ranges": [1.0, 2.0\n')
    with pytest.raises(CaptureError, match=r"broken\.json: read as JSON: not valid JSON"):
        list(read_laser_scans(path))
