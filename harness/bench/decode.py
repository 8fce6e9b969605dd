"""Decode speed: microseconds per LMDscandata telegram, per dialect (bytes in -> ScanData out).

``scanseg bench decode [FILE] [--json]``. Every sample is one ``receive_data(frame)`` plus one
``next_event()`` on a client :class:`~driver.cola.ColaConnection`, so framing, the CoLa-B XOR
check and the full decode into :class:`~driver.cola.ScanData` are inside the timing; the frames
are fed one per call, as one socket read each. The median over all telegrams and repeats is
reported (warm: one untimed pass first; the garbage collector is paused while timing).

FILE: any capture :func:`driver.captures.read_capture` reads; its scan telegrams are measured in
their own dialect, and re-encoded into the other dialect when the file has only one. Without
FILE, a synthetic 541-beam LMS100 scan (50 Hz, 0.5 deg, DIST1, time block) is measured.
"""

from __future__ import annotations

import argparse
import gc
import json
import platform
import statistics
import sys
import time
from typing import Any

import numpy as np

from driver.cola import (
    ColaConnection,
    Dialect,
    Role,
    ScanData,
    Telegram,
    answer,
    encode_telegram,
    example_scan,
    scan_equal,
)
from driver.errors import CaptureError

#: issue 8 goals for a 541-beam scan telegram
TARGET_US = {"A": 80.0, "B": 10.0}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("file", nargs="?", help="capture with LMDscandata telegrams (optional)")
    parser.add_argument("--json", action="store_true", help="one JSON object per dialect")
    parser.add_argument(
        "--samples",
        type=int,
        default=3000,
        help="timed telegrams per dialect, at least (default 3000; whole passes over the file)",
    )


def synthetic_scan(beams: int = 541, seed: int = 1) -> ScanData:
    """A plausible LMS100 scan: 50 Hz, 0.5 deg from -45 deg, ranges of a room (mm), time block."""
    rng = np.random.default_rng(seed)
    angles = np.radians(np.linspace(-45.0, 225.0, beams))
    # a 6 m x 4 m room seen from near one wall, plus noise, a few dropouts (0 = no echo)
    with np.errstate(divide="ignore"):
        dx = np.where(np.abs(np.cos(angles)) > 1e-9, 3000.0 / np.abs(np.cos(angles)), np.inf)
        dy = np.where(np.sin(angles) > 1e-9, 3500.0 / np.sin(angles), np.inf)
        dy = np.where(np.sin(angles) < -1e-9, 500.0 / -np.sin(angles), dy)
    ranges = np.minimum(np.minimum(dx, dy), 19000.0) + rng.normal(0.0, 12.0, beams)
    dist = np.clip(ranges, 50, 20000).astype(np.uint16)
    dist[rng.random(beams) < 0.02] = 0
    dist.setflags(write=False)
    return example_scan(dist, device_status=(0, 0))


def _scan_telegrams(path: str) -> list[tuple[Telegram, bytes]]:
    from driver.captures import read_capture

    out = []
    for item in read_capture(path):
        tel = item.telegram
        if (
            isinstance(tel, Telegram)
            and tel.name == "LMDscandata"
            and len(tel.args) == 1
            and isinstance(tel.args[0], ScanData)
        ):
            out.append((tel, item.raw))
    return out


def measure(frames: list[bytes], samples: int) -> list[float]:
    """Per-telegram microseconds over whole passes of ``frames`` (at least ``samples``)."""
    passes = max(1, -(-samples // len(frames)))
    conn = ColaConnection(Role.CLIENT)
    for fr in frames:  # warm-up pass (also checks every frame decodes to a scan)
        conn.receive_data(fr)
        ev = conn.next_event()
        if not isinstance(ev, Telegram) or not isinstance(ev.args[0], ScanData):
            raise CaptureError(f"a scan frame did not decode: {ev!r}")
    times: list[float] = []
    clock = time.perf_counter_ns
    was = gc.isenabled()
    gc.disable()
    try:
        for _ in range(passes):
            conn = ColaConnection(Role.CLIENT)
            recv, nxt = conn.receive_data, conn.next_event
            for fr in frames:
                t0 = clock()
                recv(fr)
                nxt()
                times.append((clock() - t0) / 1000.0)
    finally:
        if was:
            gc.enable()
    return times


def bench(path: str | None, samples: int = 3000) -> list[dict[str, Any]]:
    """The measurement rows (one per dialect)."""
    per: dict[Dialect, list[bytes]] = {Dialect.A: [], Dialect.B: []}
    origin: dict[Dialect, str] = {}
    scans: list[ScanData] = []
    if path is None:
        s = synthetic_scan()
        scans = [s]
        for d in Dialect:
            per[d] = [encode_telegram(answer("sSN", "LMDscandata", s), d)]
            origin[d] = "synthetic"
    else:
        tels = _scan_telegrams(path)
        if not tels:
            raise CaptureError(f"{path}: no LMDscandata telegrams to measure")
        for tel, raw in tels:
            assert tel.dialect is not None
            per[tel.dialect].append(raw)
            scans.append(tel.args[0])
        for d in Dialect:
            if per[d]:
                origin[d] = "file"
        for d in Dialect:
            if not per[d]:
                # re-encode the same scans in the other dialect (and check they decode the same)
                per[d] = [encode_telegram(tel, d) for tel, _ in tels]
                origin[d] = "re-encoded"
                conn = ColaConnection(Role.CLIENT)
                conn.receive_data(per[d][0])
                ev = conn.next_event()
                if not isinstance(ev, Telegram) or not scan_equal(ev.args[0], tels[0][0].args[0]):
                    raise CaptureError("re-encoded scan does not decode to the same ScanData")
    rows = []
    beams = [s.n_beams for s in scans]
    for d in (Dialect.B, Dialect.A):
        frames = per[d]
        times = measure(frames, samples)
        times.sort()
        med = statistics.median(times)
        rows.append(
            {
                "dialect": d.value,
                "beams": int(statistics.median(beams)),
                "channels": len(scans[0].channels),
                "telegrams": len(frames),
                "samples": len(times),
                "us_per_telegram": round(med, 2),
                "us_mean": round(statistics.fmean(times), 2),
                "us_p10": round(times[len(times) // 10], 2),
                "us_p90": round(times[(len(times) * 9) // 10], 2),
                "us_min": round(times[0], 2),
                "bytes_per_telegram": round(sum(map(len, frames)) / len(frames), 1),
                "source": origin[d],
                "file": path,
                "target_us_541_beams": TARGET_US[d.value],
                "python": platform.python_version(),
                "numpy": np.__version__,
            }
        )
    return rows


def run(args: argparse.Namespace) -> int:
    rows = bench(args.file, args.samples)
    if args.json:
        for r in rows:
            print(json.dumps(r))
    else:
        src = args.file or "synthetic 541-beam LMS100 scan"
        print(f"decode benchmark: {src} (bytes in -> ScanData out, framing + checksum included)")
        for r in rows:
            print(
                f"  CoLa-{r['dialect']}: {r['us_per_telegram']:8.2f} us/telegram median "
                f"(p10 {r['us_p10']:.2f}, p90 {r['us_p90']:.2f}; {r['beams']} beams x "
                f"{r['channels']} ch, {r['bytes_per_telegram']:.0f} B, {r['telegrams']} "
                f"telegrams {r['source']}, {r['samples']} samples)"
            )
    sys.stdout.flush()
    return 0
