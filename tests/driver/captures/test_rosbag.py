"""ROS 1 and ROS 2 bags (sqlite3 and MCAP storage) of sensor_msgs/LaserScan, written by rosbags."""

from __future__ import annotations

import math
import shutil
from pathlib import Path

import numpy as np
import pytest

from driver.captures import ScanReadStats, detect_scan_format, read_laser_scans
from driver.errors import CaptureError
from tests.driver.captures.scenes import room_ranges

rosbags = pytest.importorskip("rosbags")  # the [ros2] extra; the test extra installs it
from rosbags.rosbag1 import Writer as Writer1  # noqa: E402
from rosbags.rosbag2 import StoragePlugin  # noqa: E402
from rosbags.rosbag2 import Writer as Writer2  # noqa: E402
from rosbags.typesys import Stores, get_typestore  # noqa: E402

TYPE = "sensor_msgs/msg/LaserScan"
N = 541
INC = math.radians(0.5)
ANGLE_MIN = -math.radians(135)


def laserscan(store, k: int, n: int = N):
    """Scan ``k`` of the room (header stamp 100 + k / 10 s); beam 3 is +inf (no echo)."""
    t = store.types
    ranges = room_ranges(ANGLE_MIN + INC * np.arange(n)).astype(np.float32)
    ranges[3] = np.inf
    stamp = t["builtin_interfaces/msg/Time"](sec=100 + k // 10, nanosec=(k % 10) * 100_000_000)
    header = (
        t["std_msgs/msg/Header"](seq=k, stamp=stamp, frame_id="laser")
        if "seq" in t["std_msgs/msg/Header"].__dataclass_fields__
        else t["std_msgs/msg/Header"](stamp=stamp, frame_id="laser")
    )
    return t[TYPE](
        header=header,
        angle_min=ANGLE_MIN,
        angle_max=ANGLE_MIN + INC * (n - 1),
        angle_increment=INC,
        time_increment=0.0,
        scan_time=0.02,
        range_min=0.05,
        range_max=20.0,
        ranges=ranges,
        intensities=np.arange(n, dtype=np.float32),
    )


def write_ros2(path: Path, plugin, scans: int = 4, *, garbage_at: int | None = None) -> Path:
    store = get_typestore(Stores.ROS2_HUMBLE)
    with Writer2(path, version=9, storage_plugin=plugin) as w:
        scan = w.add_connection("/scan", TYPE, typestore=store)
        rear = w.add_connection("/rear/scan", TYPE, typestore=store)
        odom = w.add_connection("/odom_str", "std_msgs/msg/String", typestore=store)
        for k in range(scans):
            t = 1_000_000_000 + k * 25_000_000
            if k == garbage_at:
                w.write(scan, t, b"\x00\x01\x00\x00not a laserscan")
            else:
                w.write(scan, t, store.serialize_cdr(laserscan(store, k), TYPE))
            w.write(rear, t + 1, store.serialize_cdr(laserscan(store, k, 181), TYPE))
            msg = store.types["std_msgs/msg/String"](data="x")
            w.write(odom, t + 2, store.serialize_cdr(msg, "std_msgs/msg/String"))
    return path


def check_scan(s, k: int, n: int = N) -> None:
    assert s.n_beams == n and s.step == pytest.approx(INC)
    assert s.angles[0] == pytest.approx(ANGLE_MIN)
    assert s.stamp == pytest.approx(100 + k / 10)
    assert np.isnan(s.ranges[3]) and np.isfinite(s.ranges[4:]).all()
    np.testing.assert_allclose(s.ranges[4:], room_ranges(s.angles)[4:], rtol=1e-6)
    assert s.intensities is not None and s.intensities[9] == 9.0


def test_ros1_bag(tmp_path):
    store = get_typestore(Stores.ROS1_NOETIC)
    path = tmp_path / "scans.bag"
    with Writer1(path) as w:
        conn = w.add_connection("/base_scan", TYPE, typestore=store)
        for k in range(3):
            w.write(conn, 1_000_000_000 + k, store.serialize_ros1(laserscan(store, k), TYPE))
    assert detect_scan_format(path) == "ros1"
    stats = ScanReadStats()
    scans = list(read_laser_scans(path, stats=stats))
    assert stats.format == "ROS 1 bag" and len(scans) == 3 and stats.skipped == 0
    for k, s in enumerate(scans):
        check_scan(s, k)
        assert s.source == "/base_scan"


@pytest.mark.parametrize(
    ("plugin", "storage"), [(StoragePlugin.SQLITE3, "sqlite3"), (StoragePlugin.MCAP, "MCAP")]
)
def test_ros2_bag_directories_every_laserscan_topic_or_one(tmp_path, plugin, storage):
    bag = write_ros2(tmp_path / "bag", plugin)
    assert detect_scan_format(bag) == "ros2"
    stats = ScanReadStats()
    scans = list(read_laser_scans(bag, stats=stats))
    assert stats.format == f"ROS 2 bag ({storage})"
    assert sorted({s.source for s in scans}) == ["/rear/scan", "/scan"] and len(scans) == 8
    front = list(read_laser_scans(bag, topic="/scan"))
    assert len(front) == 4
    for k, s in enumerate(front):
        check_scan(s, k)
    # the storage file itself is read as its bag
    (storage_file,) = [p for p in bag.iterdir() if p.suffix in (".db3", ".mcap")]
    assert len(list(read_laser_scans(storage_file, topic="/rear/scan"))) == 4
    with pytest.raises(CaptureError, match="--topic /odom_str: not a sensor_msgs/LaserScan topic"):
        list(read_laser_scans(bag, topic="/odom_str"))


def test_bare_ros2_storage_files_without_metadata(tmp_path):
    for plugin, ext, fmt in (
        (StoragePlugin.SQLITE3, ".db3", "db3"),
        (StoragePlugin.MCAP, ".mcap", "mcap"),
    ):
        bag = write_ros2(tmp_path / f"bag{ext}", plugin)
        (storage_file,) = [p for p in bag.iterdir() if p.suffix == ext]
        bare = shutil.copy(storage_file, tmp_path / f"bare{ext}")
        assert detect_scan_format(bare) == fmt
        scans = list(read_laser_scans(bare, topic="/scan"))
        assert len(scans) == 4, fmt
        for k, s in enumerate(scans):
            check_scan(s, k)


@pytest.mark.parametrize("plugin", [StoragePlugin.SQLITE3, StoragePlugin.MCAP])
def test_a_message_that_does_not_deserialize_is_skipped_and_counted(tmp_path, plugin):
    bag = write_ros2(tmp_path / "bag", plugin, scans=5, garbage_at=2)
    stats = ScanReadStats()
    scans = list(read_laser_scans(bag, topic="/scan", stats=stats))
    assert [s.stamp for s in scans] == pytest.approx([100.0, 100.1, 100.3, 100.4])
    assert stats.skipped == 1 and "/scan: a message that does not deserialize" in stats.reasons[0]


def test_a_bag_without_laserscans_is_an_error(tmp_path):
    store = get_typestore(Stores.ROS2_HUMBLE)
    with Writer2(tmp_path / "bag", version=9) as w:
        conn = w.add_connection("/chatter", "std_msgs/msg/String", typestore=store)
        msg = store.types["std_msgs/msg/String"](data="hi")
        w.write(conn, 1, store.serialize_cdr(msg, "std_msgs/msg/String"))
    with pytest.raises(CaptureError, match="the bag has no sensor_msgs/LaserScan topic"):
        list(read_laser_scans(tmp_path / "bag"))
