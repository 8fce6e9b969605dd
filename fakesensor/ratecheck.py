"""How exact is the fake sensor's streaming rate? ``python -m fakesensor.ratecheck``.

Starts ``scanseg fakesensor`` as a child process on a free loopback port, subscribes as a CoLa-B
client (``--seconds``, default 60), and records the host
arrival time (monotonic) and the device time stamp of every scan. Prints the mean period, its
standard deviation, the min / max gap, and the drift: how far the arrivals stray from the ideal
schedule ``t0 + i / f`` (a sender that sleeps relative to its last send would drift without
bound; absolute deadlines keep it flat). Also the CPU the fake sensor process used while it
streamed (its user + system time from ``/proc``, in % of one core). ``--scene`` / ``--path`` /
``--pose`` / ``--speed`` go to the fake sensor, e.g. an occupancy grid walked at 1 m/s::

    python -m fakesensor.ratecheck --seconds 20 --resolution 0.25 --frequency 25 \
        --scene map.yaml --path route.txt --speed 1

Real numbers from a real run; nothing is simulated.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import socket
import subprocess
import sys
import time
from collections.abc import Sequence

import numpy as np

from driver.cola import ColaConnection, Dialect, Role, Telegram, encode_telegram, request_event


def measure(
    seconds: float,
    frequency: float = 50.0,
    resolution: float = 0.5,
    *,
    realtime: bool = False,
    sensor_args: Sequence[str] = (),
) -> dict:
    """Stream for ``seconds`` from a ``scanseg fakesensor`` child process (``sensor_args``: more
    flags for it); statistics in ms, the child's CPU in % of one core."""
    cmd = [sys.executable, "-m", "service.cli.main", "fakesensor", "--port", "0"]
    cmd += ["--dialect", "b", "--warmup", "0", "--frequency", str(frequency)]
    cmd += ["--resolution", str(resolution)] + (["--realtime"] if realtime else [])
    cmd += list(sensor_args)
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    try:
        line = proc.stdout.readline() if proc.stdout else ""
        m = re.search(r"port\(s\) (\d+)", line)
        if not m:
            raise RuntimeError(f"fakesensor did not start: {line!r}")
        if realtime:  # the measuring client too, or its own scheduling delays are measured
            try:
                os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(10))
            except (AttributeError, OSError) as exc:
                print(f"ratecheck: no real-time priority: {exc}", file=sys.stderr)
        return _stream(int(m.group(1)), seconds, frequency, proc.pid)
    finally:
        proc.terminate()
        proc.wait(timeout=10)


def cpu_seconds(pid: int) -> float:
    """User + system CPU time (s) of process ``pid`` so far (Linux ``/proc/PID/stat``)."""
    with open(f"/proc/{pid}/stat", encoding="ascii") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _stream(port: int, seconds: float, frequency: float, pid: int) -> dict:
    sock = socket.create_connection(("127.0.0.1", port), timeout=5.0)
    codec = ColaConnection(Role.CLIENT)
    arrivals: list[float] = []
    device_us: list[int] = []
    counters: list[int] = []
    try:
        sock.sendall(encode_telegram(request_event("LMDscandata", True), Dialect.B))
        end = None
        while end is None or time.monotonic() < end:
            data = sock.recv(65536)
            now = time.monotonic()
            if not data:
                break
            codec.receive_data(data)
            for ev in codec.events():
                if isinstance(ev, Telegram) and ev.command == "sSN LMDscandata":
                    scan = ev.args[0]
                    if end is None:
                        end = now + seconds
                        cpu0, wall0 = cpu_seconds(pid), now
                    arrivals.append(now)
                    device_us.append(scan.time_since_startup_us)
                    counters.append(scan.scan_counter)
        cpu = (cpu_seconds(pid) - cpu0) / (time.monotonic() - wall0)
    finally:
        sock.close()
    t = np.asarray(arrivals)
    period = 1.0 / frequency
    gaps = np.diff(t)
    # scan index from the scan counters (a scan lost in between keeps its slot in the schedule)
    idx = np.concatenate([[0], np.cumsum(np.diff(np.asarray(counters)) % 65536)])
    # drift: arrival minus the ideal schedule t0 + i / f, with t0 the median offset
    offset = t - idx * period
    drift = offset - np.median(offset)
    slope = float(np.polyfit(idx, t, 1)[0])
    dev = np.diff(np.asarray(device_us, dtype=np.int64)) % (1 << 32)
    return {
        "frequency_hz": frequency,
        "duration_s": float(t[-1] - t[0]),
        "scans": int(t.size),
        "lost_scans": int(idx[-1] + 1 - t.size),
        "mean_period_ms": float(gaps.mean() * 1e3),
        "std_period_ms": float(gaps.std() * 1e3),
        "min_period_ms": float(gaps.min() * 1e3),
        "max_period_ms": float(gaps.max() * 1e3),
        "fitted_period_ms": slope * 1e3,
        "max_abs_drift_ms": float(np.abs(drift).max() * 1e3),
        "p99_abs_drift_ms": float(np.percentile(np.abs(drift), 99) * 1e3),
        "end_drift_ms": float(np.median(drift[-50:]) * 1e3 - np.median(drift[:50]) * 1e3),
        "device_period_us": sorted({int(x) for x in dev}),
        "beams": int(scan.channel("DIST1").values.shape[0]),
        "sensor_cpu_percent": 100.0 * cpu,
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m fakesensor.ratecheck", description=__doc__)
    p.add_argument("--seconds", type=float, default=60.0)
    p.add_argument("--frequency", type=float, choices=(25.0, 50.0), default=50.0)
    p.add_argument("--resolution", type=float, choices=(0.25, 0.5), default=0.5)
    passed = ("scene", "path", "pose", "speed")
    for flag in passed:
        p.add_argument(f"--{flag}", default=None, help=f"passed to scanseg fakesensor --{flag}")
    p.add_argument("--realtime", action="store_true", help="server streamer under SCHED_FIFO")
    p.add_argument("--json", action="store_true")
    args = p.parse_args(argv)
    extra = []
    for flag in passed:
        if getattr(args, flag) is not None:
            extra += [f"--{flag}", str(getattr(args, flag))]
    r = measure(
        args.seconds, args.frequency, args.resolution, realtime=args.realtime, sensor_args=extra
    )
    if args.json:
        print(json.dumps(r))
        return 0
    print(
        f"{r['scans']} scans over {r['duration_s']:.2f} s at {r['frequency_hz']:g} Hz "
        f"(lost {r['lost_scans']}): fitted period {r['fitted_period_ms']:.5f} ms\n"
        f"period mean {r['mean_period_ms']:.4f} ms, std {r['std_period_ms']:.4f} ms, "
        f"min {r['min_period_ms']:.3f} ms, max {r['max_period_ms']:.3f} ms\n"
        f"drift from the ideal schedule: max {r['max_abs_drift_ms']:.3f} ms, p99 "
        f"{r['p99_abs_drift_ms']:.3f} ms, start->end {r['end_drift_ms']:+.3f} ms; "
        f"device stamps step {r['device_period_us']} us\n"
        f"{r['beams']} beams; the fake sensor process used {r['sensor_cpu_percent']:.1f} % of "
        "one core while streaming"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
