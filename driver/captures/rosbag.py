"""ROS bags: ``sensor_msgs/LaserScan`` messages of ROS 1 bags and ROS 2 bags (sqlite3 or MCAP
storage), read with rosbags (the ``[ros2]`` extra).

* a ROS 1 bag (``#ROSBAG V2.0``): rosbags' reader, types from the bag's own definitions;
* a ROS 2 bag directory (``metadata.yaml`` next to ``*.db3`` / ``*.mcap``), or one of its storage
  files: rosbags' reader of the directory;
* a bare ``.db3`` without ``metadata.yaml``: its ``topics`` and ``messages`` tables (sqlite3 of the
  standard library), messages deserialized with rosbags' ROS 2 types.

Every LaserScan topic is read unless ``topic`` names one. Beam ``i`` is at ``angle_min + i *
angle_increment`` rad (the message's own rule; ``angle_max`` is not used); a range outside
``[range_min, range_max)`` or not finite is NaN. ``stamp``: the header stamp, s. A message that
does not deserialize or whose ``ranges`` is empty is skipped and counted.
"""

from __future__ import annotations

import math
import sqlite3
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from driver.captures.base import LaserScan, ScanReadStats, clean_ranges
from driver.errors import CaptureError
from driver.scan import beam_angles

#: the message type names of a LaserScan in ROS 1 and ROS 2
LASERSCAN_TYPES: frozenset[str] = frozenset({"sensor_msgs/msg/LaserScan", "sensor_msgs/LaserScan"})
ROSBAGS_EXTRA_HINT = "install the ROS extra: pip install 'scanseg[ros2]' (or pip install rosbags)"


def rosbags_module(what: str) -> Any:
    """``rosbags`` (highlevel and typesys imported), or a :class:`CaptureError` naming the extra."""
    try:
        import rosbags.highlevel
        import rosbags.typesys
    except ImportError as exc:
        raise CaptureError(f"reading {what} needs rosbags ({exc}); {ROSBAGS_EXTRA_HINT}") from exc
    return rosbags


def bag_directory(path: Path) -> Path | None:
    """The ROS 2 bag directory of ``path`` (itself or the directory of one of its storage
    files), or ``None`` when there is no ``metadata.yaml``."""
    if path.is_dir():
        return path if (path / "metadata.yaml").is_file() else None
    if path.suffix in (".db3", ".mcap") and (path.parent / "metadata.yaml").is_file():
        return path.parent
    return None


def laser_scan_of_message(msg: Any, source: str) -> LaserScan | None:
    """A deserialized ``sensor_msgs/LaserScan`` -> :class:`LaserScan` (``None`` when empty)."""
    values = np.asarray(msg.ranges, dtype=np.float32)
    if values.size == 0:
        return None
    top = float(msg.range_max)  # 0 or not finite: not given (no upper limit)
    top = top if math.isfinite(top) and top > 0 else math.inf
    ranges = clean_ranges(values, float(msg.range_min), top)
    stamp = msg.header.stamp
    intensities = np.asarray(msg.intensities, dtype=np.float32)
    return LaserScan(
        ranges,
        beam_angles(float(msg.angle_min), float(msg.angle_increment), ranges.shape[0]),
        stamp.sec + stamp.nanosec * 1e-9,
        intensities if intensities.shape == ranges.shape else None,
        source,
    )


def _pick_topics(path: Path, laser_topics: dict[str, str], topic: str | None) -> list[str]:
    """The topics to read: ``topic`` (which must be a LaserScan topic) or all of them."""
    if topic is not None:
        if topic not in laser_topics:
            have = ", ".join(sorted(laser_topics)) or "none"
            raise CaptureError(
                f"{path}: --topic {topic}: not a sensor_msgs/LaserScan topic of this bag "
                f"(LaserScan topics: {have})"
            )
        return [topic]
    if not laser_topics:
        raise CaptureError(f"{path}: the bag has no sensor_msgs/LaserScan topic")
    return sorted(laser_topics)


def read_bag_scans(
    path: Path, stats: ScanReadStats, topic: str | None = None, *, ros1: bool = False
) -> Iterator[LaserScan]:
    """The LaserScans of a ROS 1 bag file or a ROS 2 bag directory, in time order."""
    rb = rosbags_module("ROS bags")
    stats.format = "ROS 1 bag" if ros1 else "ROS 2 bag"
    where = path if ros1 else (bag_directory(path) or path)
    store = rb.typesys.get_typestore(rb.typesys.Stores.ROS2_HUMBLE)
    errors: tuple[type[BaseException], ...] = (rb.highlevel.AnyReaderError, KeyError, ValueError)
    try:
        reader = rb.highlevel.AnyReader([where], default_typestore=store)
        reader.open()
    except (*errors, OSError) as exc:
        raise CaptureError(f"{path}: not a readable {stats.format}: {exc}") from exc
    try:
        if not ros1:
            stats.format += f" ({storage_of(where)})"
        lasers = {c.topic: c.msgtype for c in reader.connections if c.msgtype in LASERSCAN_TYPES}
        chosen = _pick_topics(path, lasers, topic)
        conns = [c for c in reader.connections if c.topic in chosen]
        messages = reader.messages(connections=conns)
        while True:
            try:
                conn, _t, raw = next(messages)
            except StopIteration:
                break
            except (*errors, OSError) as exc:  # the container is damaged from here on
                stats.skip(f"the bag cannot be read past this point: {exc}")
                break
            try:
                scan = laser_scan_of_message(reader.deserialize(raw, conn.msgtype), conn.topic)
            except (*errors, AttributeError, TypeError, IndexError, AssertionError) as exc:
                stats.skip(f"{conn.topic}: a message that does not deserialize ({exc})")
                continue
            if scan is None:
                stats.skip(f"{conn.topic}: a LaserScan with no ranges")
                continue
            yield scan
    finally:
        reader.close()


def storage_of(directory: Path) -> str:
    """``"sqlite3"``, ``"MCAP"`` (or both) from the storage files of a ROS 2 bag directory."""
    storages = ((".db3", "sqlite3"), (".mcap", "MCAP"))
    kinds = [name for ext, name in storages if any(directory.glob(f"*{ext}"))]
    return " + ".join(kinds) or "no storage files"


def read_db3_scans(
    path: Path, stats: ScanReadStats, topic: str | None = None
) -> Iterator[LaserScan]:
    """The LaserScans of a bare ROS 2 sqlite3 storage file (no ``metadata.yaml``)."""
    rb = rosbags_module("ROS 2 sqlite3 bags")
    stats.format = "ROS 2 bag (sqlite3, no metadata.yaml)"
    from rosbags.serde import SerdeError

    store = rb.typesys.get_typestore(rb.typesys.Stores.ROS2_HUMBLE)
    try:
        db = sqlite3.connect(f"file:{path}?mode=ro", uri=True)
        rows = db.execute("SELECT id, name, type FROM topics").fetchall()
    except sqlite3.Error as exc:
        raise CaptureError(f"{path}: not a ROS 2 sqlite3 bag (no topics table: {exc})") from exc
    try:
        lasers = {name: typ for _id, name, typ in rows if typ in LASERSCAN_TYPES}
        chosen = _pick_topics(path, lasers, topic)
        ids = {tid: name for tid, name, _typ in rows if name in chosen}
        marks = ",".join("?" * len(ids))
        cursor = db.execute(
            f"SELECT topic_id, data FROM messages WHERE topic_id IN ({marks}) ORDER BY timestamp",
            list(ids),
        )
        for tid, raw in cursor:
            name = ids[tid]
            try:
                msg = store.deserialize_cdr(bytes(raw), "sensor_msgs/msg/LaserScan")
                scan = laser_scan_of_message(msg, name)
            except (SerdeError, ValueError, IndexError, AssertionError) as exc:
                stats.skip(f"{name}: a message that does not deserialize ({exc})")
                continue
            if scan is None:
                stats.skip(f"{name}: a LaserScan with no ranges")
                continue
            yield scan
    except sqlite3.Error as exc:
        raise CaptureError(f"{path}: the sqlite3 bag is damaged: {exc}") from exc
    finally:
        db.close()
