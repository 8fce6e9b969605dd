"""Segmenter speed: median and p99 ms per scan, one thread, warm (scenes or a capture), and the
cold start.

``scanseg bench segment [FILE] [--method NAME|all] [--json]``. Without FILE the scans come from
the fake sensor's scene generator (every built-in scene with clutter, 2 % spurious returns, mixed
pixels) at 271, 541 and 1081 beams; with FILE, from the capture's scans. Each scan is segmented
once to warm up, then timed ``--repeat`` times; the median and the 99th percentile over all
timed calls are reported, of the wall time and of the calling thread's CPU time (on a shared
host the wall time's tail is other processes holding the CPU). The cold start is measured once
per method in a new Python process: ``import segmenter`` plus the first scan (of the first scan
set), numba's cache as it is.

``--paced MS`` also times each scan once with the thread asleep ``MS`` ms before every call, as
in the daemon at 50 Hz (``--paced 20``). On some hosts (virtual machines above all) a call after
an idle period costs several times a call in a tight loop: caches and TLBs have gone cold.
"""

from __future__ import annotations

import argparse
import gc
import json
import math
import os
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence

import numpy as np

from scanseg.errors import ConfigError
from segmenter import METHODS, make_segmenter

#: Beam counts of the scene benchmark, and their steps (deg).
SCENE_STEPS: tuple[tuple[int, float], ...] = ((271, 1.0), (541, 0.5), (1081, 0.25))


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("file", nargs="?", help="a capture file (default: synthetic scenes)")
    parser.add_argument(
        "--method", default="hybrid", choices=(*METHODS, "all"), help="method (default hybrid)"
    )
    parser.add_argument("--scans", type=int, default=40, help="scenes: scans per beam count")
    parser.add_argument("--repeat", type=int, default=5, help="timed calls per scan")
    parser.add_argument("--seed", type=int, default=0, help="RANSAC seed")
    parser.add_argument(
        "--paced",
        type=float,
        default=0.0,
        metavar="MS",
        help="also time calls MS ms apart (asleep in between; 20 = the daemon at 50 Hz)",
    )
    parser.add_argument("--json", action="store_true", help="one JSON object per line")


def scene_scans(
    n_beams: int, count: int, spurious: float = 0.02
) -> list[tuple[np.ndarray, np.ndarray]]:
    """``count`` synthetic ``(ranges, angles)`` scans at ``n_beams``, spread over the scenes."""
    from fakesensor.scene import (
        SCENES,
        BeamGeometry,
        MeasurementModel,
        SceneSimulator,
        add_clutter,
        builtin_scene,
    )

    step = dict(SCENE_STEPS).get(n_beams)
    if step is None:
        raise ConfigError(f"no scene geometry for {n_beams} beams")
    geometry = BeamGeometry.lms100(step)
    model = MeasurementModel(spurious_ratio=spurious)
    per = max(1, math.ceil(count / len(SCENES)))
    out: list[tuple[np.ndarray, np.ndarray]] = []
    for i, name in enumerate(SCENES):
        sim = SceneSimulator(add_clutter(builtin_scene(name), 100 + i), geometry, model, seed=i)
        out.extend((s.ranges, s.angles) for s in sim.scans(0, per))
    return out[:count]


def capture_scans(path: str) -> list[tuple[np.ndarray, np.ndarray]]:
    """The ``(ranges, angles)`` of every scan of a capture (see
    :func:`service.cli.segment.capture_scans`)."""
    from service.cli.segment import capture_scans as scans_of

    return [(r, a) for r, a, _ in scans_of(path)]


def time_scans(
    method: str,
    scans: Sequence[tuple[np.ndarray, np.ndarray]],
    repeat: int,
    seed: int,
    paced_ms: float = 0.0,
) -> dict[str, object]:
    """Median wall time per call (ms) of ``method`` over ``scans`` after one warm-up pass; with
    ``paced_ms``, also the median and p90 of one call per scan ``paced_ms`` ms apart."""
    seg = make_segmenter(method, seed=seed)
    for r, a in scans:  # warm: caches, allocator, branch predictors
        seg(r, a)
    times: list[float] = []
    cpu: list[float] = []  # the calling thread's CPU time: the call without the host's preemption
    gc_was = gc.isenabled()
    gc.disable()
    try:
        clock = time.perf_counter
        thread_clock = time.thread_time
        for r, a in scans:
            for _ in range(repeat):
                c0 = thread_clock()
                t0 = clock()
                seg(r, a)
                times.append(clock() - t0)
                cpu.append(thread_clock() - c0)
        paced: list[float] = []
        if paced_ms > 0:
            for r, a in scans:
                time.sleep(paced_ms / 1000.0)
                t0 = clock()
                seg(r, a)
                paced.append(clock() - t0)
    finally:
        if gc_was:
            gc.enable()
    ms = 1000.0 * statistics.median(times)
    row: dict[str, object] = {
        "method": method,
        "beams": int(scans[0][0].shape[0]) if scans else 0,
        "scans": len(scans),
        "ms_per_scan": round(ms, 4),
        "p99_ms": round(1000.0 * float(np.percentile(times, 99)), 4),
        "cpu_ms": round(1000.0 * statistics.median(cpu), 4),
        "cpu_p99_ms": round(1000.0 * float(np.percentile(cpu, 99)), 4),
        "scans_per_s": round(1000.0 / ms, 1) if ms > 0 else None,
    }
    if paced:
        p = np.percentile(np.asarray(paced) * 1000.0, [50, 90])
        row.update(paced_ms=paced_ms, paced_ms_per_scan=round(float(p[0]), 4))
        row["paced_p90_ms"] = round(float(p[1]), 4)
    return row


_COLD = """
import sys, time
t0 = time.perf_counter()
import segmenter
t1 = time.perf_counter()
import numpy as np
scan = np.load(sys.argv[1])
ranges, angles = scan["ranges"], scan["angles"]
seg = segmenter.make_segmenter(sys.argv[2], rng=int(sys.argv[3]))
t2 = time.perf_counter()
seg(ranges, angles)
t3 = time.perf_counter()
print(t1 - t0 + t3 - t2)
"""


def cold_start(method: str, scan: tuple[np.ndarray, np.ndarray], seed: int) -> float:
    """Seconds of ``import segmenter`` plus the first call of ``method`` on ``scan`` in a new
    Python process (numba's on-disk cache as it is: warm after any earlier run)."""
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "scan.npz")
        np.savez(path, ranges=scan[0], angles=scan[1])
        out = subprocess.run(
            [sys.executable, "-c", _COLD, path, method, str(seed)],
            capture_output=True,
            text=True,
            timeout=600,
            check=False,
        )
    if out.returncode != 0:
        raise RuntimeError(f"cold start of {method} failed: {out.stderr.strip()[-300:]}")
    return float(out.stdout.strip().splitlines()[-1])


def run(args: argparse.Namespace) -> int:
    if args.scans < 1 or args.repeat < 1:
        raise ConfigError("--scans and --repeat must be >= 1")
    if not 0.0 <= args.paced <= 1000.0:
        raise ConfigError("--paced must be 0..1000 ms")
    methods = list(METHODS) if args.method == "all" else [args.method]
    if args.file:
        sets = [capture_scans(args.file)]
        if not sets[0]:
            raise ConfigError(f"{args.file}: no scans in this capture")
    else:
        sets = [scene_scans(n, args.scans) for n, _ in SCENE_STEPS]
    cold = {m: round(cold_start(m, sets[0][0], args.seed), 3) for m in methods}
    if not args.json:
        head = (
            f"{'method':12s} {'beams':>6s} {'scans':>6s} {'ms/scan':>9s} {'p99 ms':>9s} "
            f"{'cpu ms':>9s} {'cpu p99':>9s} {'scans/s':>9s} {'cold s':>7s}"
        )
        if args.paced:
            head += f" {'paced p50':>10s} {'paced p90':>10s}"
        print(head)
    for scans in sets:
        for method in methods:
            row = time_scans(method, scans, args.repeat, args.seed, args.paced)
            row["cold_start_s"] = cold[method]
            if args.json:
                print(json.dumps(row))
            else:
                line = (
                    f"{row['method']:12s} {row['beams']:6d} {row['scans']:6d} "
                    f"{row['ms_per_scan']:9.3f} {row['p99_ms']:9.3f} {row['cpu_ms']:9.3f} "
                    f"{row['cpu_p99_ms']:9.3f} {row['scans_per_s']:9.1f} {row['cold_start_s']:7.2f}"
                )
                if args.paced:
                    line += f" {row['paced_ms_per_scan']:10.3f} {row['paced_p90_ms']:10.3f}"
                print(line)
            sys.stdout.flush()
    return 0
