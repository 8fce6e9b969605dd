"""``scanseg plot FILE [--scan N | --scans A:B[:S]] [--video OUT.gif] [--method NAME] [--step DEG]
--out PNG``: pictures of scan points and their extracted lines, like the figures of the paper.

The sensor sits at the origin (a triangle pointing forward), scan points are small dots, each line
segment has its own colour, axes are in metres in the sensor frame (x forward, y left) with equal
aspect. FILE is anything :func:`driver.captures.read_laser_scans` reads (CoLa captures, ROS 1/2
bags, MCAP, CARMEN logs, JSON / JSON lines, ``.npy``/``.npz``; ``--topic``, ``--angle-min`` and
``--angle-max`` as for ``scanseg segment``).

- ``--scan N`` (default 0; -1 = the last): one scan, one PNG;
- ``--scans A:B[:S]`` (Python slice of the scan numbers, e.g. ``0:40:10``): a strip of panels,
  one per scan, on one PNG, all at the same scale (how lines move from scan to scan);
- ``--video FILE`` (``.gif``; ``.mp4`` when ffmpeg is installed): the scans of ``--scans``
  (default all, at most :data:`MAX_FRAMES`) as an animation at ``--fps``; ``--out`` not needed.

Needs matplotlib (the ``[plot]`` extra); it is imported only here and draws with the Agg backend
(no display needed).
"""

from __future__ import annotations

import argparse
import math
import os
import sys
from collections.abc import Sequence
from typing import Any

import numpy as np

from driver.captures import LaserScan, ScanReadStats
from driver.errors import ConfigError
from segmenter import METHODS, make_segmenter

NAME = "plot"
HELP = "pictures of scan points and extracted lines (PNG, GIF; needs the [plot] extra)"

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
#: panels of a ``--scans`` strip and frames of a ``--video``, at most
MAX_PANELS = 48
MAX_FRAMES = 2000


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from service.cli.segment import add_reader_arguments

    add_reader_arguments(parser)
    which = parser.add_mutually_exclusive_group()
    which.add_argument(
        "--scan",
        type=int,
        default=0,
        metavar="N",
        help="which scan of the file (0 = first, -1 = last; default 0)",
    )
    which.add_argument(
        "--scans",
        metavar="A:B[:S]",
        help="a strip of these scans (slice of scan numbers, e.g. 0:40:10), or the video's",
    )
    parser.add_argument("--method", default="hybrid", choices=METHODS, help="default hybrid")
    parser.add_argument("--step", type=float, metavar="DEG", help="decimate to DEG")
    parser.add_argument("--seed", type=int, default=0, help="RANSAC seed (default 0)")
    parser.add_argument("--out", metavar="PNG", help="the PNG file to write")
    parser.add_argument("--video", metavar="FILE", help="an animation of the scans (.gif, .mp4)")
    parser.add_argument("--fps", type=float, default=10.0, help="video frames per second")
    parser.add_argument("--title", help="figure title (default: file and scan)")
    parser.add_argument(
        "--range",
        type=float,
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


def _figure(width_in: float, height_in: float, dpi: int) -> Any:
    """A matplotlib Figure of that size (inches) on an Agg canvas (PNG, no display needed)."""
    Figure, FigureCanvasAgg = _matplotlib()
    fig = Figure(figsize=(width_in, height_in), dpi=dpi, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def parse_slice(text: str) -> slice:
    """``"A:B[:S]"`` (each part optional, ints) -> a slice; a ConfigError otherwise."""
    parts = text.split(":")
    try:
        if len(parts) not in (2, 3):
            raise ValueError(text)
        values = [int(p) if p.strip() else None for p in parts]
    except ValueError as exc:
        raise ConfigError(f"--scans {text!r}: expected A:B or A:B:S (scan numbers)") from exc
    if len(values) == 3 and values[2] is not None and values[2] <= 0:
        raise ConfigError(f"--scans {text!r}: the step S must be positive")
    return slice(*values)


def pick_scans(
    args: argparse.Namespace, which: slice, limit: int, flag: str = "--scans"
) -> list[tuple[int, LaserScan]]:
    """``(number, scan)`` of the scans ``which`` selects (at most ``limit``; more is an error)."""
    from service.cli.segment import file_scans

    if not os.path.exists(args.file):
        raise ConfigError(f"{args.file}: no such file")
    stats = ScanReadStats()
    stream = file_scans(args, stats)
    if (which.start or 0) >= 0 and (which.stop is not None and which.stop >= 0):
        picked = []
        for n, scan in enumerate(stream):
            if n >= which.stop:
                break
            if n in range(which.start or 0, which.stop, which.step or 1):
                picked.append((n, scan))
    else:
        picked = list(enumerate(stream))[which]
    if not picked:
        raise ConfigError(f"{flag}: no scans of {args.file} in that range ({stats.scans} read)")
    if len(picked) > limit:
        raise ConfigError(
            f"--scans selects {len(picked)} scans; at most {limit} here (give a step, A:B:S)"
        )
    return picked


def _limits(x: np.ndarray, y: np.ndarray, range_m: float | None) -> tuple[float, ...]:
    if range_m is not None:
        return (-range_m, range_m, -range_m, range_m)
    ok = np.isfinite(x) & np.isfinite(y)
    xs = np.concatenate([x[ok], [0.0]])
    ys = np.concatenate([y[ok], [0.0]])
    cx, cy = (xs.min() + xs.max()) / 2.0, (ys.min() + ys.max()) / 2.0
    half = 0.525 * max(xs.max() - xs.min(), ys.max() - ys.min(), 1.0)  # square, 5 % margin
    return (cx - half, cx + half, cy - half, cy + half)


def _xy(ranges: np.ndarray, angles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    r = np.asarray(ranges, dtype=np.float64)
    a = np.asarray(angles, dtype=np.float64)
    return r * np.cos(a), r * np.sin(a)


def _panel(
    ax: Any,
    x: np.ndarray,
    y: np.ndarray,
    lines: Sequence[Any],
    title: str,
    limits: tuple[float, ...],
    *,
    small: bool = False,
) -> None:
    """One scan on ``ax``: points ``x``, ``y`` ``(N,)`` m, ``lines``, the sensor, ``limits``."""
    n_points = int((np.isfinite(x) & np.isfinite(y)).sum())
    ax.scatter(
        x, y, s=1.5 if small else 3, c="0.2", linewidths=0, zorder=3, label=f"{n_points} points"
    )
    for i, line in enumerate(lines):
        xs, ys = [line.start[0], line.end[0]], [line.start[1], line.end[1]]
        colour = PALETTE[i % len(PALETTE)]
        ax.plot(xs, ys, "-", color=colour, linewidth=1.6 if small else 2.4, alpha=0.8, zorder=2)
        ax.plot(xs, ys, "o", color=colour, markersize=2 if small else 3.5, zorder=2)
    ax.plot([], [], "-", color=PALETTE[0], linewidth=2.2, label=f"{len(lines)} lines")
    ax.plot(
        [0.0], [0.0], marker=">", markersize=6 if small else 11, color="black", linestyle="none"
    )
    if not small:
        ax.annotate("sensor", (0.0, 0.0), xytext=(8, -14), textcoords="offset points", fontsize=8)
        ax.set_xlabel("x (m, forward)")
        ax.set_ylabel("y (m, left)")
    ax.set_xlim(*limits[:2])
    ax.set_ylim(*limits[2:])
    ax.set_aspect("equal", adjustable="box")
    ax.grid(True, color="0.9", linewidth=0.6)
    ax.set_axisbelow(True)
    ax.tick_params(labelsize=6 if small else 9)
    ax.set_title(title, fontsize=7 if small else 10)
    ax.legend(loc="upper right", fontsize=5 if small else 8, frameon=True)


def _save(fig: Any, out: str) -> None:
    try:
        fig.savefig(out, format="png")
    except OSError as exc:
        raise ConfigError(f"--out {out}: {exc.strerror or exc}") from exc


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
    x, y = _xy(ranges, angles)
    fig = _figure(8, 8, dpi)
    _panel(fig.add_subplot(), x, y, lines, title, _limits(x, y, range_m))
    _save(fig, out)


#: one panel of a strip or a video frame: (title, ranges (N,) m, angles (N,) rad, lines)
Panel = tuple[str, np.ndarray, np.ndarray, Sequence[Any]]


def _shared_limits(panels: Sequence[Panel], range_m: float | None) -> tuple[float, ...]:
    x, y = zip(*(_xy(r, a) for _t, r, a, _l in panels), strict=True)
    return _limits(np.concatenate(x), np.concatenate(y), range_m)


def draw_strip(
    panels: Sequence[Panel], out: str, *, title: str, range_m: float | None = None, dpi: int = 150
) -> None:
    """Write a PNG of several scans side by side (up to 4 per row), all at the same scale."""
    cols = min(4, len(panels))
    rows = math.ceil(len(panels) / cols)
    fig = _figure(3.2 * cols, 3.2 * rows + 0.4, dpi)
    limits = _shared_limits(panels, range_m)
    for k, (name, r, a, lines) in enumerate(panels):
        x, y = _xy(r, a)
        _panel(fig.add_subplot(rows, cols, k + 1), x, y, lines, name, limits, small=True)
    fig.suptitle(title, fontsize=10)
    _save(fig, out)


def write_video(
    panels: Sequence[Panel], out: str, *, fps: float, range_m: float | None = None, dpi: int = 100
) -> None:
    """Write an animation, one frame per panel, same scale throughout: ``.gif`` (Pillow, which
    matplotlib brings) or ``.mp4`` (needs ffmpeg on PATH)."""
    _matplotlib()  # the extra's error before matplotlib.animation's
    from matplotlib import animation

    ext = os.path.splitext(out)[1].lower()
    if ext == ".gif":
        writer = animation.PillowWriter(fps=fps)
    elif ext == ".mp4":
        if not animation.writers.is_available("ffmpeg"):
            raise ConfigError(f"--video {out}: .mp4 needs ffmpeg on PATH; write a .gif instead")
        writer = animation.FFMpegWriter(fps=fps)
    else:
        raise ConfigError(f"--video {out}: write a .gif (or an .mp4 with ffmpeg installed)")
    fig = _figure(6, 6, dpi)
    ax = fig.add_subplot()
    limits = _shared_limits(panels, range_m)
    try:
        with writer.saving(fig, out, dpi):
            for name, r, a, lines in panels:
                ax.clear()
                x, y = _xy(r, a)
                _panel(ax, x, y, lines, name, limits)
                writer.grab_frame()
    except OSError as exc:
        raise ConfigError(f"--video {out}: {exc.strerror or exc}") from exc


def run(args: argparse.Namespace) -> int:
    from service.cli.segment import decimation

    if args.range_m is not None and not (math.isfinite(args.range_m) and args.range_m > 0):
        raise ConfigError("--range must be a positive number of metres")
    if not 20 <= args.dpi <= 1200:
        raise ConfigError("--dpi must be 20..1200")
    if not 0.1 <= args.fps <= 120:
        raise ConfigError("--fps must be 0.1..120")
    if args.out is None and args.video is None:
        raise ConfigError("give --out PNG, --video FILE, or both")
    _matplotlib()  # fail on a missing extra before reading the file
    segment = make_segmenter(args.method, seed=args.seed)
    name = os.path.basename(args.file)

    def panel(n: int, scan: LaserScan, long: bool) -> Panel:
        k = decimation(scan.step, args.step)
        r, a = scan.ranges[::k], scan.angles[::k]
        lines = segment(r, a)
        text = f"scan {n}: {r.size} beams, {len(lines)} lines"
        if long:
            step = math.degrees(abs(scan.step)) * k
            text = f"{name}, scan {n}: {r.size} beams ({step:.4g} deg), {len(lines)} lines"
            text += f" ({args.method})"
        return text, r, a, lines

    which = parse_slice(args.scans) if args.scans is not None else slice(None)
    if args.out is not None and args.scans is None:
        n = args.scan  # negative: from the end
        ((_n, scan),) = pick_scans(args, slice(n, n + 1 or None), 1, f"--scan {n}")
        title, r, a, lines = panel(n, scan, True)
        draw(r, a, lines, args.out, title=args.title or title, range_m=args.range_m, dpi=args.dpi)
        print(f"wrote {args.out}: scan {args.scan}, {r.size} beams, {len(lines)} lines")
    elif args.out is not None:
        picked = pick_scans(args, which, MAX_PANELS)
        panels = [panel(n, s, False) for n, s in picked]
        title = args.title or f"{name}: scans {args.scans} ({args.method})"
        draw_strip(panels, args.out, title=title, range_m=args.range_m, dpi=args.dpi)
        print(f"wrote {args.out}: {len(panels)} scans ({picked[0][0]}..{picked[-1][0]})")
    if args.video is not None:
        picked = pick_scans(args, which, MAX_FRAMES)
        frames = [panel(n, s, True) for n, s in picked]
        write_video(frames, args.video, fps=args.fps, range_m=args.range_m, dpi=min(args.dpi, 100))
        print(f"wrote {args.video}: {len(frames)} frames at {args.fps:g} fps")
    sys.stdout.flush()
    return 0
