"""Reading users' scan files: scans/s of a reader alone, and read + segment, one thread.

``scanseg bench read [FILE] [--scans 10000] [--beams 180|361] [--method NAME]
[--keep LOG] [--json]``. FILE is anything :func:`driver.captures.read_laser_scans` reads; without
it a CARMEN log of ``--scans`` FLASER lines is written to a temporary directory first (scans of
the fake sensor's office scene at 180 beams / 1 deg or 361 beams / 0.5 deg over 180 deg, the
geometries of the public CARMEN logs; ``--keep`` saves it). Two passes over the file, each from
the start: the reader alone (parsing to :class:`~driver.captures.LaserScan`), then the reader and
the segmenter (``--method``, default hybrid) on every scan. Each prints scans, seconds and
scans/s; ``--json`` prints one object instead. Module interface of ``scanseg bench`` kinds
(``add_arguments``, ``run``).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from driver.captures import ScanReadStats, read_laser_scans
from scanseg.errors import ConfigError
from segmenter import METHODS, make_segmenter

#: distinct simulated scans in a generated log (the log cycles through them)
DISTINCT_SCANS = 200


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("file", nargs="?", help="a scan file (default: a generated CARMEN log)")
    parser.add_argument("--scans", type=int, default=10_000, help="scans of the generated log")
    parser.add_argument("--beams", type=int, choices=(180, 361), default=180, help="per scan")
    parser.add_argument("--method", default="hybrid", choices=METHODS, help="default hybrid")
    parser.add_argument("--keep", default=None, metavar="LOG", help="save the generated log")
    parser.add_argument("--json", action="store_true", help="one JSON object")


def write_carmen_log(path: Path, scans: int, beams: int, seed: int = 0) -> None:
    """``scans`` FLASER lines (25 Hz from t = 0) of the office scene, ``beams`` 180 or 361
    over 180 deg, ranges in m with 3 decimals (0 where there is no echo)."""
    from fakesensor.scene import BeamGeometry, MeasurementModel, SceneSimulator, resolve_scene

    inc = math.radians(1.0 if beams == 180 else 0.5)
    geometry = BeamGeometry(n_beams=beams, angle_min=-0.5 * inc * (beams - 1), angle_increment=inc)
    sim = SceneSimulator(resolve_scene("office"), geometry, MeasurementModel(sigma=0.01), seed=seed)
    rows = []
    for i in range(min(scans, DISTINCT_SCANS)):
        r = np.nan_to_num(np.asarray(sim.scan(i).ranges, dtype=np.float64), nan=0.0)
        rows.append(" ".join(f"{v:.3f}" for v in r))
    with path.open("w") as f:
        f.write("# CARMEN Logfile (scanseg bench read: the office scene)\n")
        for k in range(scans):
            t = 0.04 * k
            f.write(f"FLASER {beams} {rows[k % len(rows)]} 0 0 0 0 0 0 {t:.6f} bench {t:.6f}\n")


def measure(path: str, method: str) -> dict[str, Any]:
    """Both passes over ``path``: the reader alone, then reader + segmenter (s, scans/s)."""
    stats = ScanReadStats()
    beams = 0
    t0 = time.perf_counter()
    for scan in read_laser_scans(path, stats=stats):
        beams = scan.n_beams
    read_s = time.perf_counter() - t0
    seg = make_segmenter(method)
    lines = 0
    t0 = time.perf_counter()
    for scan in read_laser_scans(path):
        lines += len(seg(scan.ranges, scan.angles))
    both_s = time.perf_counter() - t0
    n = stats.scans
    return {
        "file": path,
        "format": stats.format,
        "beams": beams,
        "scans": n,
        "skipped": stats.skipped,
        "method": method,
        "lines": lines,
        "read_s": round(read_s, 6),
        "read_scans_per_s": round(n / read_s, 1),
        "read_segment_s": round(both_s, 6),
        "read_segment_scans_per_s": round(n / both_s, 1),
    }


def run(args: argparse.Namespace) -> int:
    if args.scans < 1:
        raise ConfigError("--scans must be >= 1")
    with tempfile.TemporaryDirectory(prefix="scanseg-readers-") as tmp:
        path = args.file
        if path is None:
            log = Path(args.keep) if args.keep else Path(tmp) / "bench.log"
            write_carmen_log(log, args.scans, args.beams)
            path = str(log)
        res = measure(path, args.method)
    if args.json:
        print(json.dumps(res))
        return 0
    print(
        f"{res['file']}: {res['scans']} scans ({res['format']}, {res['beams']} beams), "
        f"{res['skipped']} skipped\n"
        f"  read:           {res['read_s']:.3f} s, {res['read_scans_per_s']:.0f} scans/s\n"
        f"  read + segment: {res['read_segment_s']:.3f} s, "
        f"{res['read_segment_scans_per_s']:.0f} scans/s ({res['method']}, one thread)"
    )
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="scanseg bench read", description=__doc__)
    add_arguments(parser)
    return run(parser.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
