"""``scanseg segment FILE [--method NAME] [--step DEG] [--format text|jsonl|csv] [--topic T]
[--angle-min DEG --angle-max DEG]``: segment every scan of a file offline.

FILE is anything :func:`driver.captures.read_laser_scans` reads, detected by content: CoLa
captures (raw streams, pcap/pcapng, sick_scan_xd pcapng.json, our recordings), ROS 1 and ROS 2
bags (``sensor_msgs/LaserScan``; ``--topic`` picks one), MCAP files (``foxglove.LaserScan``, what
``record --mcap`` writes), CARMEN logs (``--topic FLASER|RLASER|ROBOTLASER1|...``), JSON / JSON
lines of ranges with bearings or LaserScan angle fields, ``.npy`` / ``.npz`` arrays of ranges
(``--angle-min`` / ``--angle-max``: the first and last beam's angle, deg, for files without
angles). Ranges in m, angles in rad, sensor frame (x forward, y left).

``--step`` keeps every n-th beam (the step must be a whole multiple of the file's own step).
``--format jsonl`` prints one object per scan: ``{"scan": i, "stamp": s or null, "beams": N,
"pose": [x, y, heading] or null, "lines": [...]}`` (``pose``: m, m, rad, the sensor in the
file's world frame, when the file logs it: CARMEN logs) with each line's ``start``/``end``
``[x, y]`` (m), ``rho`` (m), ``alpha`` (rad), ``covariance``, ``n_inliers``, ``rms`` (m),
``first_beam``/``last_beam`` (indices into the scan as segmented) and ``length`` (m).
``--format csv`` prints a header and one row per line (:data:`CSV_COLUMNS`). At the end a
summary goes to stderr: scans, the format read, damaged records skipped, seconds and scans/s. A
file without a scan is an error (exit status 1).
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import sys
import time
from collections.abc import Iterator
from typing import Any, TextIO

import numpy as np

from driver.captures import LaserScan, ScanReadStats, read_laser_scans
from driver.errors import ConfigError
from segmenter import METHODS, make_segmenter

NAME = "segment"
HELP = "segment every scan of a file offline (CoLa captures, ROS bags, MCAP, CARMEN, arrays)"

#: the columns of ``--format csv``, one row per line (m, rad)
CSV_COLUMNS: tuple[str, ...] = (
    "scan",
    "stamp",
    "line",
    "x0",
    "y0",
    "x1",
    "y1",
    "length",
    "rho",
    "alpha",
    "n_inliers",
    "rms",
    "first_beam",
    "last_beam",
)
FILE_HELP = (
    "scan file: CoLa capture (raw, pcap/pcapng, pcapng.json, recording), ROS 1/2 bag, MCAP, "
    "CARMEN log, JSON / JSON lines, .npy/.npz"
)


def add_reader_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of :func:`read_laser_scans` (``segment`` and ``plot`` share them)."""
    parser.add_argument("file", help=FILE_HELP)
    parser.add_argument(
        "--topic",
        help="ROS / MCAP LaserScan topic, or CARMEN message (FLASER, RLASER, ROBOTLASER1, ...)",
    )
    parser.add_argument("--angle-min", type=float, metavar="DEG", help="first beam's angle (deg)")
    parser.add_argument("--angle-max", type=float, metavar="DEG", help="last beam's angle (deg)")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_reader_arguments(parser)
    parser.add_argument("--method", default="hybrid", choices=METHODS, help="default hybrid")
    parser.add_argument("--step", type=float, help="output step in deg (decimate)")
    parser.add_argument(
        "--format", default="text", choices=("text", "jsonl", "csv"), help="output (default text)"
    )
    parser.add_argument("--seed", type=int, default=0, help="RANSAC seed (default 0)")


def angle_range(args: argparse.Namespace) -> tuple[float, float] | None:
    """``(first, last)`` beam angle in rad from ``--angle-min`` / ``--angle-max`` (both or none)."""
    lo, hi = getattr(args, "angle_min", None), getattr(args, "angle_max", None)
    if lo is None and hi is None:
        return None
    if lo is None or hi is None:
        raise ConfigError("give both --angle-min and --angle-max (deg), or neither")
    if not (math.isfinite(lo) and math.isfinite(hi)) or lo == hi or abs(hi - lo) > 360:
        raise ConfigError(f"--angle-min {lo} --angle-max {hi}: need two different angles, deg")
    return math.radians(lo), math.radians(hi)


def file_scans(args: argparse.Namespace, stats: ScanReadStats) -> Iterator[LaserScan]:
    """The scans of ``args.file`` with the reader options of :func:`add_reader_arguments`."""
    return read_laser_scans(
        args.file, topic=getattr(args, "topic", None), angles=angle_range(args), stats=stats
    )


def decimation(native_step_rad: float, step_deg: float | None) -> int:
    """Keep every n-th beam so the step becomes ``step_deg`` (1 when None)."""
    if step_deg is None:
        return 1
    native = math.degrees(abs(native_step_rad))
    if not (step_deg > 0 and math.isfinite(step_deg)) or native <= 0:
        raise ConfigError(f"--step must be a positive number of degrees, got {step_deg}")
    n = round(step_deg / native)
    if n < 1 or abs(n * native - step_deg) > 1e-3:  # device steps are whole 1/10000 deg
        raise ConfigError(
            f"--step {step_deg} is not a whole multiple of the capture's step {native:g} deg"
        )
    return n


def capture_scans(path: str) -> Iterator[tuple[np.ndarray, np.ndarray, float]]:
    """``(ranges, angles, step)`` of every scan of a file (:func:`read_laser_scans`), in file
    order: ``ranges`` ``(N,)`` float32 m (NaN = no echo), ``angles`` ``(N,)`` float64 rad in the
    sensor frame, ``step`` rad."""
    for scan in read_laser_scans(path):
        yield scan.ranges, scan.angles, scan.step


def summary(path: str, stats: ScanReadStats, seconds: float) -> str:
    """One line: scans, format, damaged records skipped (the first reason), time and rate."""
    rate = f", {stats.scans / seconds:.0f} scans/s" if seconds > 0 and stats.scans else ""
    text = f"{path}: {stats.scans} scans ({stats.format}), {seconds:.2f} s{rate}"
    if stats.skipped:
        text += f"; skipped {stats.skipped} damaged records (first: {stats.reasons[0]})"
    return text + "".join(f"; {note}" for note in stats.notes)


def _write_text(out: TextIO, i: int, n: int, lines: list[Any]) -> None:
    out.write(f"scan {i}: {n} beams, {len(lines)} lines\n")
    for ln in lines:
        out.write(
            f"  ({ln.start[0]:7.3f}, {ln.start[1]:7.3f}) -> ({ln.end[0]:7.3f}, "
            f"{ln.end[1]:7.3f}) m  len {ln.length:6.3f} m  rho {ln.rho:6.3f} m  "
            f"alpha {math.degrees(ln.alpha):7.2f} deg  n {ln.n_inliers:4d}  "
            f"rms {1000 * ln.rms:5.1f} mm\n"
        )


def _csv_rows(i: int, stamp: float | None, lines: list[Any]) -> Iterator[list[Any]]:
    for k, ln in enumerate(lines):
        yield [
            i,
            "" if stamp is None else f"{stamp:.6f}",
            k,
            *(f"{v:.5f}" for v in (*ln.start, *ln.end, ln.length, ln.rho, ln.alpha)),
            ln.n_inliers,
            f"{ln.rms:.6f}",
            ln.first_beam,
            ln.last_beam,
        ]


def run(args: argparse.Namespace) -> int:
    seg = make_segmenter(args.method, seed=args.seed)
    out = sys.stdout
    writer = csv.writer(out, lineterminator="\n") if args.format == "csv" else None
    if writer is not None:
        writer.writerow(CSV_COLUMNS)
    stats = ScanReadStats()
    t0 = time.perf_counter()
    for i, scan in enumerate(file_scans(args, stats)):
        n = decimation(scan.step, args.step)
        ranges, angles = scan.ranges[::n], scan.angles[::n]
        lines = seg(ranges, angles)
        if writer is not None:
            writer.writerows(_csv_rows(i, scan.stamp, lines))
        elif args.format == "jsonl":
            row = {
                "scan": i,
                "stamp": scan.stamp,
                "beams": int(ranges.shape[0]),
                "pose": None if scan.pose is None else list(scan.pose),
                "lines": [ln.to_dict() for ln in lines],
            }
            out.write(json.dumps(row) + "\n")
        else:
            _write_text(out, i, int(ranges.shape[0]), lines)
    out.flush()
    print(summary(args.file, stats, time.perf_counter() - t0), file=sys.stderr)
    return 0
