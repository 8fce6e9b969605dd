"""CPU per scan of the LMS100 driver streaming at 50 Hz from the fake sensor (or a real sensor).

``scanseg bench driver [--duration S] [--dialect a|b] [--frequency 50] [--resolution 0.5]
[--step 0.5] [--rssi] [--sensor URL] [--json]``

Without ``--sensor`` the fake sensor runs as a child process (``scanseg fakesensor --port 0``,
office scene), so it shares neither the GIL nor the CPU time with the driver; ``--in-process``
runs it as threads of the bench instead. The driver runs in the bench's main thread; its CPU time
is that thread's ``time.thread_time()`` (socket reads, CoLa framing and decoding, the clock
filter, the conversion to SI units), measured from the first scan to the last. Also printed: the
clock filter's arrival jitter and the driver's counters.
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
import time
from contextlib import ExitStack
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from driver.lms100 import DriverConfig

NAME = "driver"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--duration", type=float, default=10.0, help="seconds to stream (10)")
    parser.add_argument("--dialect", choices=("a", "b"), default="b", help="CoLa dialect (b)")
    parser.add_argument("--frequency", type=float, default=50.0, help="scan frequency Hz (50)")
    parser.add_argument("--resolution", type=float, default=0.5, help="resolution deg (0.5)")
    parser.add_argument(
        "--step", type=float, default=None, help="output step deg (default: the resolution)"
    )
    parser.add_argument("--rssi", action="store_true", help="ask for RSSI too")
    parser.add_argument("--sensor", default=None, help="bench against this sensor URL instead")
    parser.add_argument(
        "--in-process", action="store_true", help="run the fake sensor as threads of the bench"
    )
    parser.add_argument("--json", action="store_true", help="one JSON object on stdout")


def measure(cfg: DriverConfig, duration: float) -> dict[str, Any]:
    """Stream with ``cfg`` for ``duration`` s and return the numbers (see the module docstring)."""
    from driver.lms100 import Lms100

    per_scan: list[float] = []
    beams = 0
    with Lms100.open(cfg) as sensor:
        it = sensor.scans()
        first = next(it)
        beams = first.n_beams
        t0_wall = time.monotonic()
        t0_cpu = time.thread_time()
        last_cpu = t0_cpu
        scans = 0
        for scan in it:
            now_cpu = time.thread_time()
            per_scan.append(now_cpu - last_cpu)
            last_cpu = now_cpu
            scans += 1
            beams = scan.n_beams
            if time.monotonic() - t0_wall >= duration:
                break
        wall = time.monotonic() - t0_wall
        cpu = last_cpu - t0_cpu
        sensor.stop()
        stats = sensor.stats
        jitter = sensor.clock_jitter()
        identity = sensor.identity
    return {
        "kind": "driver",
        "sensor": cfg.url,
        "dialect": identity.dialect if identity else cfg.dialect.upper(),
        "frequency_hz": identity.scan_frequency_hz if identity else cfg.frequency_hz,
        "resolution_deg": identity.resolution_deg if identity else cfg.resolution_deg,
        "beams": beams,
        "scans": scans,
        "seconds": round(wall, 3),
        "scans_per_s": round(scans / wall, 2) if wall > 0 else math.nan,
        "cpu_ms_per_scan": round(1000 * cpu / scans, 4) if scans else math.nan,
        "cpu_ms_per_scan_median": round(1000 * statistics.median(per_scan), 4)
        if per_scan
        else math.nan,
        "cpu_percent_of_core": round(100 * cpu / wall, 3) if wall > 0 else math.nan,
        "lost_scans": stats.lost_scans,
        "corrupt_telegrams": stats.corrupt_telegrams,
        "timeouts": stats.timeouts,
        "reconnects": stats.reconnects,
        "clock": {
            "drift_ppm": round(jitter.drift_ppm, 2),
            "residual_median_us": round(jitter.residual_median_us, 1),
            "residual_p95_us": round(jitter.residual_p95_us, 1),
            "residual_p99_us": round(jitter.residual_p99_us, 1),
            "residual_max_us": round(jitter.residual_max_us, 1),
            "arrival_period_jitter_std_us": round(jitter.arrival_period_jitter_std_us, 1),
            "arrival_period_jitter_max_us": round(jitter.arrival_period_jitter_max_us, 1),
            "scan_time_period_jitter_std_us": round(jitter.period_jitter_std_us, 1),
            "scan_time_period_jitter_max_us": round(jitter.period_jitter_max_us, 1),
        },
    }


def _fakesensor_process(args: argparse.Namespace, stack: ExitStack) -> str:
    """Start ``scanseg fakesensor --port 0`` as a child; its URL from the line it prints."""
    import subprocess

    from harness.procs import fakesensor_port, spawn_scanseg, stop_process
    from scanseg.errors import ScansegError

    argv = ["fakesensor", "--port", "0", "--dialect", args.dialect]
    argv += ["--frequency", f"{args.frequency:g}", "--resolution", f"{args.resolution:g}"]
    argv += ["--warmup", "0.05", "--spinup", "0.05"]
    proc = spawn_scanseg(argv, stderr=subprocess.DEVNULL)

    def stop() -> None:
        stop_process(proc)
        if proc.stdout is not None:
            proc.stdout.close()

    stack.callback(stop)
    assert proc.stdout is not None
    line = proc.stdout.readline().decode(errors="replace")
    port = fakesensor_port(line)
    if port is None:
        raise ScansegError(f"scanseg fakesensor did not start: {line.strip()!r}")
    return f"tcp://127.0.0.1:{port}"


def run(args: argparse.Namespace) -> int:
    from driver.lms100 import DriverConfig

    with ExitStack() as stack:
        url = args.sensor
        if url is None and not args.in_process:
            url = _fakesensor_process(args, stack)
        elif url is None:
            from fakesensor.server import FakeSensor

            fs = stack.enter_context(
                FakeSensor(
                    ports=(0,),
                    dialect=args.dialect,
                    frequency=args.frequency,
                    resolution=args.resolution,
                    warmup=0.05,
                    spinup=0.05,
                    respin=0.1,
                )
            )
            url = f"tcp://{fs.host}:{fs.ports[0]}"
        cfg = DriverConfig(
            url=url,
            dialect=args.dialect,
            frequency_hz=args.frequency,
            resolution_deg=args.resolution,
            step_deg=args.step if args.step is not None else args.resolution,
            rssi=args.rssi,
            reconnect=False,
            ready_poll_s=0.05,
        )
        result = measure(cfg, args.duration)
    if args.json:
        print(json.dumps(result))
        return 0
    c = result["clock"]
    print(
        f"driver: {result['scans']} scans of {result['beams']} beams in {result['seconds']} s "
        f"({result['scans_per_s']} Hz, CoLa-{result['dialect']}, "
        f"{result['frequency_hz']:g} Hz / {result['resolution_deg']:g} deg)"
    )
    print(
        f"  CPU per scan: {result['cpu_ms_per_scan']:.3f} ms mean, "
        f"{result['cpu_ms_per_scan_median']:.3f} ms median; "
        f"{result['cpu_percent_of_core']:.2f} % of one core"
    )
    print(
        f"  clock: drift {c['drift_ppm']:+.1f} ppm; arrival - estimate median "
        f"{c['residual_median_us']:.0f} us, p95 {c['residual_p95_us']:.0f} us, "
        f"p99 {c['residual_p99_us']:.0f} us, max {c['residual_max_us']:.0f} us"
    )
    print(
        f"  period jitter std/max: arrivals {c['arrival_period_jitter_std_us']:.0f}/"
        f"{c['arrival_period_jitter_max_us']:.0f} us, scan_time "
        f"{c['scan_time_period_jitter_std_us']:.0f}/{c['scan_time_period_jitter_max_us']:.0f} us"
    )
    print(
        f"  lost {result['lost_scans']}, corrupt {result['corrupt_telegrams']}, "
        f"timeouts {result['timeouts']}, reconnects {result['reconnects']}",
        file=sys.stdout,
    )
    return 0
