"""Capture readers: the scans of a file, whatever format it is in, as one scan type.

:func:`read_laser_scans` detects the format from the file's content (:func:`detect_scan_format`)
and yields :class:`LaserScan` items (ranges m, angles rad, stamp s) for every format:

========================  =========================================================  ============
format                    read by                                                    ``topic``
========================  =========================================================  ============
CoLa captures             :mod:`driver.captures.cola`: raw CoLa streams, pcap/pcapng, (none)
                          sick_scan_xd pcapng.json, scanseg recordings (LMDscandata)
ROS 1 bag, ROS 2 bag      :mod:`driver.captures.rosbag` (rosbags; ``[ros2]`` extra):  a LaserScan
(sqlite3 or MCAP)         ``sensor_msgs/LaserScan``                                   topic
MCAP                      :mod:`driver.captures.mcap`: ``foxglove.LaserScan`` (our    a channel
                          recordings) and ``sensor_msgs/msg/LaserScan``               topic
CARMEN log (plain, gzip)  :mod:`driver.captures.carmen`: FLASER, RLASER, ROBOTLASER1  a message
JSON, JSON lines          :mod:`driver.captures.arrays`: ranges + bearings / angles   (none)
``.npy`` / ``.npz``       :mod:`driver.captures.arrays`: ranges, angle range given    (none)
========================  =========================================================  ============

A damaged record is skipped and counted in :class:`ScanReadStats`; a file in which no scan is
found raises :class:`~driver.errors.CaptureError` naming the file, the format read and what was
missing. The CoLa telegram interface (:func:`read_capture`, :func:`read_scans`,
:class:`CapturedTelegram`, ...) is :mod:`driver.captures.cola`'s, re-exported here.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

from driver.captures import arrays, carmen, mcap, rosbag
from driver.captures.base import LaserScan, ScanReadStats, read_bytes
from driver.captures.carmen import looks_like_carmen, open_text
from driver.captures.cola import (
    COLA_PORTS,
    CapturedTelegram,
    CaptureStats,
    Deduplicator,
    detect_format,
    laser_scan_of,
    read_capture,
    read_cola_scans,
    read_scans,
)
from driver.captures.mcap import MAGIC as MCAP_MAGIC
from driver.captures.rosbag import bag_directory
from driver.errors import CaptureError

__all__ = [
    "COLA_PORTS",
    "FORMATS",
    "CaptureStats",
    "CapturedTelegram",
    "Deduplicator",
    "LaserScan",
    "ScanReadStats",
    "detect_format",
    "detect_scan_format",
    "laser_scan_of",
    "read_capture",
    "read_laser_scans",
    "read_scans",
]

#: format key -> what users call it (in the order detection tries them)
FORMATS: dict[str, str] = {
    "ros2": "ROS 2 bag (directory with metadata.yaml, sqlite3 or MCAP storage)",
    "ros1": "ROS 1 bag",
    "mcap": "MCAP (foxglove.LaserScan or sensor_msgs/msg/LaserScan)",
    "db3": "ROS 2 sqlite3 storage file",
    "npy": ".npy / .npz array of ranges",
    "json": "JSON / JSON lines of ranges with bearings or LaserScan angle fields",
    "carmen": "CARMEN log (FLASER, RLASER, ROBOTLASER1; plain or gzip)",
    "cola": "CoLa capture (raw stream, pcap/pcapng, sick_scan_xd pcapng.json, recording)",
}

#: format key -> what a file of it holds when it holds scans (for the "no scans" error)
SCAN_MESSAGES: dict[str, str] = {
    "ros2": "sensor_msgs/LaserScan messages",
    "ros1": "sensor_msgs/LaserScan messages",
    "mcap": "LaserScan messages",
    "db3": "sensor_msgs/LaserScan messages",
    "npy": "ranges",
    "json": "objects with ranges and angles",
    "carmen": "laser lines",
    "cola": "LMDscandata scans",
}


def detect_scan_format(path: str | Path) -> str:
    """The format key (:data:`FORMATS`) of the file or directory at ``path``, from its content.

    Binary magics first (ROS 1 bag, MCAP, SQLite, numpy, pcap/pcapng, recordings); then text
    (gzip-decompressed): JSON whose first object is a sick_scan_xd packet is a CoLa capture,
    other JSON is scans; lines of CARMEN message names are a CARMEN log; anything else is read as
    a raw CoLa byte stream.
    """
    p = Path(path)
    if bag_directory(p) is not None:
        return "ros2"
    if p.is_dir():
        raise CaptureError(f"{p}: a directory without metadata.yaml (not a ROS 2 bag)")
    head = read_bytes(p, 64)
    if head.startswith(b"#ROSBAG V2.0"):
        return "ros1"
    if head.startswith(MCAP_MAGIC):
        return "mcap"
    if head.startswith(b"SQLite format 3\x00"):
        return "db3"
    if head.startswith(b"\x93NUMPY") or head.startswith(b"PK\x03\x04"):
        return "npy"
    if detect_format(head) in ("pcap", "pcapng", "recording") or head[:1] == b"\x02":
        return "cola"  # (a raw CoLa stream starts with STX)
    try:
        with open_text(p) as f:
            text = f.read(1 << 16)
    except (OSError, EOFError) as exc:  # a damaged gzip stream
        raise CaptureError(f"{p}: cannot read: {exc}") from exc
    stripped = text.lstrip(" \t\r\n\ufeff")
    if stripped[:1] in ("[", "{"):
        return "cola" if '"_source"' in text[:4096] else "json"
    if looks_like_carmen(text):
        return "carmen"
    return "cola"


def read_laser_scans(
    path: str | Path,
    *,
    topic: str | None = None,
    angles: tuple[float, float] | None = None,
    stats: ScanReadStats | None = None,
) -> Iterator[LaserScan]:
    """Every scan of the file at ``path`` (format detected by content), in file order.

    ``topic``: the ROS topic, MCAP channel or CARMEN message to read (default: every LaserScan
    topic of a bag or MCAP; the first laser message kind of a CARMEN log). ``angles``: ``(first,
    last)`` beam angle, rad, for files that carry none (``.npy``, JSON without angles) or to
    replace a CARMEN log's guessed geometry. ``stats`` is filled in as reading goes. Raises
    :class:`CaptureError` when the file cannot be read or holds no scan.
    """
    p = Path(path)
    if not p.exists():
        raise CaptureError(f"{p}: no such file")
    st = stats if stats is not None else ScanReadStats()
    fmt = detect_scan_format(p)
    if topic is not None and fmt not in ("ros1", "ros2", "mcap", "db3", "carmen"):
        raise CaptureError(
            f"{p}: --topic is for ROS bags, MCAP files and CARMEN logs, not a {FORMATS[fmt]}"
        )
    if fmt == "ros1":
        source = rosbag.read_bag_scans(p, st, topic, ros1=True)
    elif fmt == "ros2":
        source = rosbag.read_bag_scans(p, st, topic)
    elif fmt == "db3":
        source = rosbag.read_db3_scans(p, st, topic)
    elif fmt == "mcap":
        source = mcap.read_mcap_scans(p, st, topic)
    elif fmt == "carmen":
        source = carmen.read_carmen_scans(p, st, topic, angles)
    elif fmt == "json":
        source = arrays.read_json_scans(p, st, angles)
    elif fmt == "npy":
        source = arrays.read_array_scans(p, st, angles)
    else:
        source = read_cola_scans(p, st)
    for scan in source:
        st.scans += 1
        yield scan
    if st.scans == 0:
        why = (
            f" (skipped {st.skipped} damaged records; first: {st.reasons[0]})" if st.skipped else ""
        )
        empty = " (the file is empty)" if p.is_file() and p.stat().st_size == 0 else ""
        others = "; ".join(v for k, v in FORMATS.items() if k != fmt)
        raise CaptureError(
            f"{p}: no laser scans{empty}: read as {st.format or FORMATS[fmt]}, found no "
            f"{SCAN_MESSAGES[fmt]}{why}; by its content it is none of: {others}"
        )
