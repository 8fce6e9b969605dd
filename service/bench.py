"""Pipeline end to end: fake sensor -> scanseg serve -> zenoh -> a subscriber in another process.

``scanseg bench pipeline [--duration S] [--frequency 50] [--resolution 0.5] [--step 0.5]
[--sensor URL] [--json]`` starts ``scanseg fakesensor`` on a free loopback port (unless
``--sensor`` names a sensor) and ``scanseg serve`` on it, each in its own process, and subscribes
to ``<prefix>/lines`` here. It measures, over ``--duration`` seconds after the first lines:

- latency: receive time here minus the message ``stamp`` (the host time the driver received the
  scan's telegram; same host clock), p50 / p90 / p99 / max in ms;
- loss: gaps in ``scan_seq`` (every scan the daemon took has a lines message) and the daemon's own
  drop counters from its last status;
- the daemon's CPU (utime + stime over wall time, % of one core) and resident memory (first and
  last second, and the peak) from ``/proc``;
- how long the daemon took to exit after SIGTERM.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from typing import Any

import numpy as np
import zenoh

from service import schema
from service.zenoh_config import ZenohSettings, open_session


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--duration", type=float, default=20.0, help="s measured (default 20)")
    parser.add_argument("--frequency", type=float, choices=(25.0, 50.0), default=50.0)
    parser.add_argument("--resolution", type=float, choices=(0.25, 0.5), default=0.5)
    parser.add_argument("--step", type=float, default=0.5, help="output step, deg (0.5: 541)")
    parser.add_argument("--method", default="hybrid", help="segmentation method")
    parser.add_argument(
        "--sensor",
        metavar="URL",
        default=None,
        help="sensor for serve (default: a scanseg fakesensor started here)",
    )
    parser.add_argument("--warmup", type=float, default=60.0, help="s to wait for the first lines")
    parser.add_argument("--json", action="store_true", help="one JSON object")


def _free_port() -> int:
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def _proc_cpu_s(pid: int) -> float:
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _proc_rss(pid: int) -> int:
    with open(f"/proc/{pid}/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) * 1024
    return 0


def _scanseg(*argv: str) -> subprocess.Popen[str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("SCANSEG_")}
    return subprocess.Popen(
        [sys.executable, "-m", "service.cli.main", *argv],
        stdin=subprocess.DEVNULL,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )


def _stop(p: subprocess.Popen[str], timeout: float = 5.0) -> float:
    t0 = time.monotonic()
    if p.poll() is None:
        p.send_signal(signal.SIGTERM)
        try:
            p.wait(timeout)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()
    return time.monotonic() - t0


def measure(args: argparse.Namespace) -> dict[str, Any]:
    fake = None
    url = args.sensor
    if url is None:
        port = _free_port()
        fake = _scanseg("fakesensor", "--port", str(port), "--warmup", "0", "--spinup", "0.2")
        url = f"tcp://127.0.0.1:{port}"
        time.sleep(0.5)
    ep = f"tcp/127.0.0.1:{_free_port()}"
    serve_argv = ["serve", "--sensor", url, "--listen", ep, "--step", str(args.step)]
    serve_argv += ["--method", args.method, "--name", "bench"]
    if not url.startswith("synthetic:"):
        serve_argv += ["--frequency", str(args.frequency), "--resolution", str(args.resolution)]
    serve = _scanseg(*serve_argv)
    received: list[tuple[float, bytes]] = []
    statuses: list[bytes] = []
    lock = threading.Lock()
    recording = threading.Event()
    first = threading.Event()

    def on_lines(sample: zenoh.Sample) -> None:  # zenoh thread: stamp, copy, hand off
        t = time.time()
        first.set()
        if recording.is_set():
            payload = sample.payload.to_bytes()
            with lock:
                received.append((t, payload))

    def on_status(sample: zenoh.Sample) -> None:
        with lock:
            statuses.append(sample.payload.to_bytes())

    result: dict[str, Any] = {"sensor": url}
    session = open_session(ZenohSettings(connect=(ep,)), "echo")
    try:
        session.declare_subscriber("scanseg/bench/lines", zenoh.handlers.Callback(on_lines))
        session.declare_subscriber("scanseg/bench/status", zenoh.handlers.Callback(on_status))
        if not first.wait(args.warmup):
            err = serve.stderr.read() if serve.poll() is not None and serve.stderr else ""
            raise RuntimeError(f"no lines within {args.warmup:g} s from serve; {err[-500:]}")
        time.sleep(1.0)  # let the first second (connections, caches) pass
        rss: list[int] = []
        cpu0, wall0 = _proc_cpu_s(serve.pid), time.monotonic()
        recording.set()
        end = wall0 + args.duration
        while time.monotonic() < end:
            time.sleep(min(1.0, max(0.0, end - time.monotonic())))
            rss.append(_proc_rss(serve.pid))
        recording.clear()
        cpu1, wall1 = _proc_cpu_s(serve.pid), time.monotonic()
    finally:
        stop_s = _stop(serve)
        session.close()
        if fake is not None:
            _stop(fake)
    with lock:
        rows = list(received)
        last_status = schema.unpack_status(statuses[-1]) if statuses else None
    lat, seqs = [], []
    for t, payload in rows:
        msg = schema.unpack_lines(payload)
        lat.append(t - msg.stamp)
        seqs.append(msg.scan_seq)
    lat_ms = np.asarray(lat) * 1e3
    seq = np.asarray(seqs)
    gaps = int(np.sum(np.diff(seq) - 1)) if seq.size > 1 else 0
    p50, p90, p99 = np.percentile(lat_ms, [50, 90, 99]) if lat_ms.size else (np.nan,) * 3
    result.update(
        {
            "frequency_hz": args.frequency,
            "step_deg": args.step,
            "method": args.method,
            "duration_s": wall1 - wall0,
            "lines_msgs": len(rows),
            "lines_per_s": len(rows) / (wall1 - wall0),
            "seq_gaps": gaps,
            "latency_ms": {
                "p50": float(p50),
                "p90": float(p90),
                "p99": float(p99),
                "max": float(lat_ms.max()) if lat_ms.size else float("nan"),
            },
            "daemon_cpu_pct": 100.0 * (cpu1 - cpu0) / (wall1 - wall0),
            "daemon_rss_mb": {
                "first": rss[0] / 2**20 if rss else 0.0,
                "last": rss[-1] / 2**20 if rss else 0.0,
                "max": max(rss) / 2**20 if rss else 0.0,
            },
            "stop_s": stop_s,
        }
    )
    if last_status is not None:
        result["daemon"] = {
            "drops": last_status.drops,
            "reconnects": last_status.reconnects,
            "scans_in": last_status.scans_in,
            "lines_out": last_status.lines_out,
            "latency_ms_to_publish": last_status.latency_ms,
        }
    return result


def run(args: argparse.Namespace) -> int:
    r = measure(args)
    if args.json:
        print(json.dumps(r))
        return 0
    lat, rss = r["latency_ms"], r["daemon_rss_mb"]
    print(f"pipeline bench: {r['sensor']}, {r['frequency_hz']:g} Hz, step {r['step_deg']:g} deg, "
          f"method {r['method']}, {r['duration_s']:.1f} s")  # fmt: skip
    print(f"  lines received      {r['lines_msgs']} ({r['lines_per_s']:.2f}/s), "
          f"scan_seq gaps {r['seq_gaps']}")  # fmt: skip
    print(f"  latency telegram -> subscriber  p50 {lat['p50']:.2f}  p90 {lat['p90']:.2f}  "
          f"p99 {lat['p99']:.2f}  max {lat['max']:.2f} ms")  # fmt: skip
    print(f"  daemon CPU          {r['daemon_cpu_pct']:.1f} % of one core")
    print(f"  daemon RSS          first {rss['first']:.1f} MB, last {rss['last']:.1f} MB, "
          f"max {rss['max']:.1f} MB")  # fmt: skip
    if "daemon" in r:
        d = r["daemon"]
        print(f"  daemon counters     scans_in {d['scans_in']}, lines_out {d['lines_out']}, "
              f"drops {d['drops']}, reconnects {d['reconnects']}")  # fmt: skip
    print(f"  SIGTERM -> exit     {r['stop_s'] * 1e3:.0f} ms")
    return 0
