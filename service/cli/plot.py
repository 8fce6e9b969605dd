"""``scanseg plot FILE [--scan N] [--method NAME] [--step DEG] --out PNG``: a picture of one scan's
points and its extracted lines, like the figures of the paper.

The sensor sits at the origin (a triangle pointing forward), scan points are small dots, each line
segment has its own colour, axes are in metres in the sensor frame (x forward, y left) with equal
aspect. FILE is anything :func:`driver.captures.read_capture` reads (raw CoLa byte streams,
pcap/pcapng, sick_scan_xd ``pcapng.json``, our recordings). Needs matplotlib (the ``[plot]``
extra); it is imported only here and draws with the Agg backend (no display needed).
"""

from __future__ import annotations

import argparse
import math
import os
import sys
from collections.abc import Sequence
from typing import Any

import numpy as np

from driver.errors import CaptureError, ConfigError
from segmenter import METHODS, make_segmenter

NAME = "plot"
HELP = "a picture of scan points and extracted lines (PNG; needs the [plot] extra)"

#: line colours (matplotlib's tab10 without its grey, which the points use)
PALETTE = (
    "#1f77b4",
    "#d62728",
    "#2ca02c",
    "#ff7f0e",
    "#9467bd",
    "#17becf",
    "#8c564b",
    "#e377c2",
    "#bcbd22",
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("file", help="capture file (raw CoLa, pcap/pcapng, pcapng.json, recording)")
    parser.add_argument(
        "--scan",
        type=int,
        default=0,
        metavar="N",
        help="which scan of the capture (0 = first, -1 = last; default 0)",
    )
    parser.add_argument("--method", default="hybrid", choices=METHODS, help="default hybrid")
    parser.add_argument("--step", type=float, default=None, metavar="DEG", help="decimate to DEG")
    parser.add_argument("--seed", type=int, default=0, help="RANSAC seed (default 0)")
    parser.add_argument("--out", required=True, metavar="PNG", help="the PNG file to write")
    parser.add_argument("--title", default=None, help="figure title (default: file and scan)")
    parser.add_argument(
        "--range",
        type=float,
        default=None,
        metavar="M",
        dest="range_m",
        help="show +-M metres around the sensor (default: fit the points)",
    )
    parser.add_argument("--dpi", type=int, default=150, help="resolution (default 150)")


def _matplotlib() -> tuple[Any, Any]:
    """``(Figure, FigureCanvasAgg)``; a :class:`ConfigError` naming the extra when missing."""
    try:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
    except ImportError as exc:
        raise ConfigError(
            "scanseg plot needs matplotlib, the [plot] extra: pip install 'scanseg[plot]' "
            f"(or pip install matplotlib) ({exc})"
        ) from exc
    return Figure, FigureCanvasAgg


def pick_scan(path: str, index: int) -> tuple[np.ndarray, np.ndarray, float]:
    """``(ranges, angles, step)`` of scan ``index`` of the capture (negative: from the end),
    numbered as ``scanseg segment`` numbers them (:func:`service.cli.segment.capture_scans`)."""
    from service.cli.segment import capture_scans

    if not os.path.exists(path):
        raise ConfigError(f"{path}: no such file")
    if index >= 0:
        n = 0
        for scan in capture_scans(path):
            if n == index:
                return scan
            n += 1
        if n == 0:
            raise CaptureError(f"{path}: no LMDscandata scans in this capture")
        raise ConfigError(f"--scan {index}: {path} has {n} scans (0..{n - 1})")
    scans = list(capture_scans(path))
    if not scans:
        raise CaptureError(f"{path}: no LMDscandata scans in this capture")
    if -index > len(scans):
        raise ConfigError(f"--scan {index}: {path} has {len(scans)} scans")
    return scans[index]


def _limits(x: np.ndarray, y: np.ndarray, range_m: float | None) -> tuple[float, ...]:
    if range_m is not None:
        return (-range_m, range_m, -range_m, range_m)
    ok = np.isfinite(x) & np.isfinite(y)
    xs = np.concatenate([x[ok], [0.0]])
    ys = np.concatenate([y[ok], [0.0]])
    cx, cy = (xs.min() + xs.max()) / 2.0, (ys.min() + ys.max()) / 2.0
    half = 0.525 * max(xs.max() - xs.min(), ys.max() - ys.min(), 1.0)  # square, 5 % margin
    return (cx - half, cx + half, cy - half, cy + half)


def draw(
    ranges: np.ndarray,
    angles: np.ndarray,
    lines: Sequence[Any],
    out: str,
    *,
    title: str,
    range_m: float | None = None,
    dpi: int = 150,
) -> None:
    """Write the PNG: ``ranges`` ``(N,)`` m (NaN = no echo), ``angles`` ``(N,)`` rad (sensor
    frame), ``lines`` with ``start`` / ``end`` ``(x, y)`` m."""
    Figure, FigureCanvasAgg = _matplotlib()
    r = np.asarray(ranges, dtype=np.float64)
    a = np.asarray(angles, dtype=np.float64)
    x, y = r * np.cos(a), r * np.sin(a)
    fig = Figure(figsize=(8, 8), dpi=dpi, layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    ax.scatter(
        x, y, s=3, c="0.2", linewidths=0, zorder=3, label=f"{int(np.isfinite(r).sum())} points"
    )
    for i, line in enumerate(lines):
        (xa, ya), (xb, yb) = line.start, line.end
        colour = PALETTE[i % len(PALETTE)]
        ax.plot([xa, xb], [ya, yb], "-", color=colour, linewidth=2.4, alpha=0.8, zorder=2)
        ax.plot([xa, xb], [ya, yb], "o", color=colour, markersize=3.5, zorder=2)
    ax.plot([], [], "-", color=PALETTE[0], linewidth=2.2, label=f"{len(lines)} lines")
    ax.plot([0.0], [0.0], marker=">", markersize=11, color="black", linestyle="none")
    ax.annotate("sensor", (0.0, 0.0), xytext=(8, -14), textcoords="offset points", fontsize=8)
    x0, x1, y0, y1 = _limits(x, y, range_m)
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    ax.set_aspect("equal", adjustable="box")
    ax.grid(True, color="0.9", linewidth=0.6)
    ax.set_axisbelow(True)
    ax.set_xlabel("x (m, forward)")
    ax.set_ylabel("y (m, left)")
    ax.set_title(title, fontsize=10)
    ax.legend(loc="upper right", fontsize=8, frameon=True)
    try:
        fig.savefig(out, format="png")
    except OSError as exc:
        raise ConfigError(f"--out {out}: {exc.strerror or exc}") from exc


def run(args: argparse.Namespace) -> int:
    from service.cli.segment import decimation

    if args.range_m is not None and not (math.isfinite(args.range_m) and args.range_m > 0):
        raise ConfigError("--range must be a positive number of metres")
    if not 20 <= args.dpi <= 1200:
        raise ConfigError("--dpi must be 20..1200")
    _matplotlib()  # fail on a missing extra before reading the capture
    ranges, angles, native = pick_scan(args.file, args.scan)
    n = decimation(native, args.step)
    ranges, angles = ranges[::n], angles[::n]
    lines = make_segmenter(args.method, seed=args.seed)(ranges, angles)
    step = math.degrees(abs(native)) * n
    title = args.title or (
        f"{os.path.basename(args.file)}, scan {args.scan}: {ranges.size} beams "
        f"({step:.4g} deg), {len(lines)} lines ({args.method})"
    )
    draw(ranges, angles, lines, args.out, title=title, range_m=args.range_m, dpi=args.dpi)
    print(f"wrote {args.out}: scan {args.scan}, {ranges.size} beams, {len(lines)} lines")
    sys.stdout.flush()
    return 0
