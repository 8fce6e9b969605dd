"""``scanseg segment FILE [--method NAME] [--step DEG] [--format text|jsonl]``: segment every scan
of a capture offline.

Scans are read with :func:`driver.captures.read_capture` (ranges in m, angles in rad, sensor frame).
``--step`` keeps every n-th beam (the step must be a whole multiple of the capture's own step).
``--format jsonl`` prints one object per scan: ``{"scan": i, "beams": N, "lines": [...]}`` with each
line's ``start``/``end`` ``[x, y]`` (m), ``rho`` (m), ``alpha`` (rad), ``covariance``,
``n_inliers``, ``rms`` (m), ``first_beam``/``last_beam`` (indices into the scan as segmented) and
``length`` (m).
"""

from __future__ import annotations

import argparse
import json
import math
import sys

import numpy as np

from driver.errors import CaptureError, ConfigError
from segmenter import METHODS, make_segmenter

NAME = "segment"
HELP = "segment every scan of a capture offline"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("file", help="capture file (raw CoLa, pcap/pcapng, pcapng.json, recording)")
    parser.add_argument("--method", default="hybrid", choices=METHODS, help="default hybrid")
    parser.add_argument("--step", type=float, default=None, help="output step in deg (decimate)")
    parser.add_argument("--format", default="text", choices=("text", "jsonl"), help="output")
    parser.add_argument("--seed", type=int, default=0, help="RANSAC seed (default 0)")


def decimation(native_step_rad: float, step_deg: float | None) -> int:
    """Keep every n-th beam so the step becomes ``step_deg`` (1 when None)."""
    if step_deg is None:
        return 1
    native = math.degrees(abs(native_step_rad))
    if not (step_deg > 0 and math.isfinite(step_deg)) or native <= 0:
        raise ConfigError(f"--step must be a positive number of degrees, got {step_deg}")
    n = round(step_deg / native)
    if n < 1 or abs(n * native - step_deg) > 1e-6 * max(1.0, step_deg):
        raise ConfigError(
            f"--step {step_deg} is not a whole multiple of the capture's step {native:g} deg"
        )
    return n


def run(args: argparse.Namespace) -> int:
    try:
        from driver.captures import read_capture
    except ModuleNotFoundError as exc:  # the capture readers are an optional part of the driver
        raise CaptureError(
            "this install cannot read captures (driver.captures is missing)"
        ) from exc

    seg = make_segmenter(args.method, rng=args.seed)
    out = sys.stdout
    n_scans = 0
    for i, scan in enumerate(read_capture(args.file)):
        n = decimation(scan.angle_increment, args.step)
        ranges = np.asarray(scan.ranges)[::n]
        angles = np.asarray(scan.angles)[::n]
        lines = seg(ranges, angles)
        n_scans += 1
        if args.format == "jsonl":
            row = {
                "scan": i,
                "beams": int(ranges.shape[0]),
                "lines": [ln.to_dict() for ln in lines],
            }
            out.write(json.dumps(row) + "\n")
        else:
            out.write(f"scan {i}: {ranges.shape[0]} beams, {len(lines)} lines\n")
            for ln in lines:
                out.write(
                    f"  ({ln.start[0]:7.3f}, {ln.start[1]:7.3f}) -> ({ln.end[0]:7.3f}, "
                    f"{ln.end[1]:7.3f}) m  len {ln.length:6.3f} m  rho {ln.rho:6.3f} m  "
                    f"alpha {math.degrees(ln.alpha):7.2f} deg  n {ln.n_inliers:4d}  "
                    f"rms {1000 * ln.rms:5.1f} mm\n"
                )
    if n_scans == 0:
        print(f"warning: {args.file}: no scans in this capture", file=sys.stderr)
    return 0
