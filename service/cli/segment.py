"""``scanseg segment FILE [--method NAME] [--step DEG] [--format text|jsonl]``: segment every scan
of a capture offline.

Scans are the LMDscandata telegrams read with :func:`driver.captures.read_capture` (ranges in m,
angles in rad, sensor frame; see :func:`capture_scans`).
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
from collections.abc import Iterator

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
    if n < 1 or abs(n * native - step_deg) > 1e-3:  # device steps are whole 1/10000 deg
        raise ConfigError(
            f"--step {step_deg} is not a whole multiple of the capture's step {native:g} deg"
        )
    return n


def capture_scans(path: str) -> Iterator[tuple[np.ndarray, np.ndarray, float]]:
    """``(ranges, angles, step)`` of every LMDscandata telegram of a capture, in stream order.

    ``ranges`` ``(N,)`` float32 m: DIST1 (else the first DIST channel) raw * scale / 1000 +
    offset, raw 0 (no echo) -> NaN; ``angles`` ``(N,)`` float64 rad in the sensor frame: device
    angle ``start_angle / 10000 + i * step / 10000`` deg minus 90 deg; ``step`` rad.
    """
    try:
        from driver.captures import read_capture
        from driver.cola import ScanData, Telegram
    except ImportError as exc:  # the capture readers are an optional part of the driver
        raise CaptureError(
            "this install cannot read captures (driver.captures is missing)"
        ) from exc

    for item in read_capture(path):
        tel = item.telegram
        if not (isinstance(tel, Telegram) and tel.name == "LMDscandata" and len(tel.args) == 1):
            continue
        data = tel.args[0]
        if not isinstance(data, ScanData):
            continue
        dist = data.channel("DIST1") or next(
            (c for c in data.channels16 if c.name.startswith("DIST")), None
        )
        if dist is None:
            continue
        raw = np.asarray(dist.values)
        ranges = (raw * (float(dist.scale) / 1000.0) + float(dist.offset) / 1000.0).astype(
            np.float32
        )
        ranges[raw == 0] = np.nan
        step = math.radians(dist.step / 10000.0)
        start = math.radians(dist.start_angle / 10000.0 - 90.0)
        yield ranges, start + step * np.arange(raw.shape[0], dtype=np.float64), step


def run(args: argparse.Namespace) -> int:
    seg = make_segmenter(args.method, seed=args.seed)
    out = sys.stdout
    n_scans = 0
    for i, (ranges, angles, step) in enumerate(capture_scans(args.file)):
        n = decimation(step, args.step)
        ranges = ranges[::n]
        angles = angles[::n]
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
