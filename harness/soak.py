"""Soak: N minutes at 50 Hz through the whole chain, watching for loss and for growth.

``scanseg bench soak [--duration S] [--interval S] [--json]`` runs ``scanseg fakesensor`` and
``scanseg serve`` (each its own process, loopback) and subscribes here, like ``bench pipeline``.
Every ``--interval`` seconds it samples the daemon's resident memory, threads and open file
descriptors (``/proc/<pid>``) and prints a progress line; at the end a summary:

- loss over the whole run (scans the device counter spans minus lines received, as in
  ``bench pipeline``), scan_seq gaps, the daemon's drop and reconnect counters;
- latency telegram -> subscriber (p50 / p99 / max) and daemon CPU;
- growth: RSS first / last / max and its slope over the run (MB per minute, least squares),
  threads and file descriptors first / last.

``ok`` is true when nothing was lost, threads and file descriptors did not grow and RSS grew by
less than ``--rss-tolerance-mb`` (default 8) after the first interval. Issue 5's figures: 600 s
as a benchmark, 60 s in CI (``tests/service/test_soak.py``, marked slow; 15 s in the suite).

``scanseg bench soak --faults [--fault-duration S] [--only NAME] [--json]`` prints the fault
matrix instead: one row per fake-sensor fault of :data:`harness.faultmatrix.FAULTS` (the serve
pipeline in this process, the fake sensor on loopback TCP, a zenoh subscriber): what the daemon
did (the driver's states over the window, in order, with seconds; the start-up for faults at
start-up), reconnects and corrupt-telegram counters, and the scans lost against the scans the
outage cost.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Iterator
from typing import IO, Any

import numpy as np

from harness.bench import pipeline as bench
from harness.procs import (
    fakesensor_port,
    spawn_scanseg,
    stderr_tail,
    stop_process,
    wait_first_lines,
    wait_serve_ready,
)
from scanseg.errors import ConfigError, ScansegError
from service import schema
from service.cli.demo import free_port
from service.config import add_duration_argument

NAME = "soak"
#: s after serve's kernels are ready within which its first lines must come
FIRST_LINES_S = 60.0


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_duration_argument(parser, default=600.0, help="default 600")
    parser.add_argument("--interval", type=float, default=10.0, metavar="S", help="progress")
    parser.add_argument("--frequency", type=float, choices=(25.0, 50.0), default=50.0)
    parser.add_argument("--resolution", type=float, choices=(0.25, 0.5), default=0.5)
    parser.add_argument("--step", type=float, default=0.5, help="output step, deg")
    parser.add_argument("--rss-tolerance-mb", type=float, default=8.0)
    parser.add_argument("--json", action="store_true", help="one JSON object at the end")
    parser.add_argument("--faults", action="store_true", help="print the fault matrix instead")
    parser.add_argument("--fault-duration", type=float, default=6.0, metavar="S", help="per fault")
    parser.add_argument("--only", action="append", metavar="FAULT", help="(repeatable)")


def threads(pid: int) -> int:
    with open(f"/proc/{pid}/status") as f:
        for line in f:
            if line.startswith("Threads:"):
                return int(line.split()[1])
    raise ScansegError(f"/proc/{pid}/status has no Threads")


def fds(pid: int) -> int:
    return len(os.listdir(f"/proc/{pid}/fd"))


@contextlib.contextmanager
def _draining(col: bench.Collector) -> Iterator[None]:
    """While the block runs, a thread decodes what ``col`` received (every 20 ms); at its end,
    the rest (the thread is joined, 10 s at the most)."""
    done = threading.Event()

    def consume() -> None:
        while not done.wait(0.02):
            while col.drain():
                time.sleep(0)
        while col.drain():
            pass

    consumer = threading.Thread(target=consume, name="soak decode", daemon=True)
    consumer.start()
    try:
        yield
    finally:
        done.set()
        consumer.join(10.0)


def soak(args: argparse.Namespace, out: IO[str] = sys.stdout) -> dict[str, Any]:
    import zenoh

    from service.zenoh_config import ZenohSettings, open_session

    if not sys.platform.startswith("linux"):
        raise ConfigError("bench soak reads /proc/<pid>: it runs on Linux only")
    sys.setswitchinterval(0.0005)
    col = bench.Collector()
    samples: list[tuple[float, int, int, int]] = []  # (t s, rss bytes, threads, fds)
    with tempfile.TemporaryFile() as fake_err, tempfile.TemporaryFile() as serve_err:
        fake = spawn_scanseg(
            ["fakesensor", "--port", "0", "--walk", "--warmup", "0.2", "--spinup", "0.2",
             "--frequency", f"{args.frequency:g}", "--resolution", f"{args.resolution:g}"],
            stderr=fake_err,
        )  # fmt: skip
        assert fake.stdout is not None
        port = fakesensor_port(fake.stdout.readline())
        if port is None:
            stop_process(fake)
            raise ScansegError(f"scanseg fakesensor did not start: {stderr_tail(fake_err)}")
        ep = f"tcp/127.0.0.1:{free_port()}"
        spawned = time.monotonic()
        serve = spawn_scanseg(
            ["serve", "--sensor", f"tcp://127.0.0.1:{port}", "--listen", ep,
             "--name", NAME, "--step", f"{args.step:g}", "--frequency", f"{args.frequency:g}",
             "--resolution", f"{args.resolution:g}"],
            stdout=subprocess.DEVNULL, stderr=serve_err,
        )  # fmt: skip
        with contextlib.ExitStack() as stack:
            stack.callback(stop_process, fake)
            stack.callback(stop_process, serve)
            session = open_session(ZenohSettings(connect=(ep,)), "echo")
            stack.callback(session.close)
            prefix = schema.prefix_for(NAME)
            cb = zenoh.handlers.Callback
            session.declare_subscriber(f"{prefix}/lines", cb(col.on_lines))
            session.declare_subscriber(f"{prefix}/scan", cb(col.on_scan))
            session.declare_subscriber(f"{prefix}/status", cb(col.on_status))
            stack.enter_context(_draining(col))
            wait_serve_ready(serve, serve_err, spawned, "bench soak")
            wait_first_lines(serve, serve_err, col.first.wait, FIRST_LINES_S)
            time.sleep(bench.SETTLE_S)
            t_start = time.time()
            cpu0, wall0 = bench.cpu_seconds(serve.pid), time.monotonic()
            end = wall0 + args.duration
            next_report = wall0
            while (now := time.monotonic()) < end:
                time.sleep(min(1.0, end - now))
                if serve.poll() is not None:
                    raise ScansegError(f"scanseg serve died: {stderr_tail(serve_err)}")
                t = time.monotonic() - wall0
                samples.append((t, bench.rss_bytes(serve.pid), threads(serve.pid), fds(serve.pid)))
                if not args.json and time.monotonic() >= next_report + args.interval:
                    next_report = time.monotonic()
                    st = col.status
                    mb = samples[-1][1] / 2**20
                    print(
                        f"  {t:6.0f} s  lines {len(col.lines):7d}  rss {mb:6.1f}"
                        f" MB  threads {samples[-1][2]}  fds {samples[-1][3]}"
                        + (f"  drops {sum(st.drops.values())} reconnects {st.reconnects}"
                           if st else ""),
                        file=out, flush=True,
                    )  # fmt: skip
            cpu1, wall1 = bench.cpu_seconds(serve.pid), time.monotonic()
            t_end = time.time()
            time.sleep(0.3)
            # the daemon's counters as of the window's end: a status published after it
            settle = time.monotonic() + 3.0
            while time.monotonic() < settle and (col.status is None or col.status.stamp < t_end):
                time.sleep(0.05)
    window = [x for x in col.lines if t_start <= x.stamp < t_end]
    if not window or not samples:
        raise ScansegError("no lines message arrived during the soak")
    lost, seq_gaps, counter_gaps, counter_restarts = bench.loss(window, col.counters)
    lat = np.array([x.recv - x.stamp for x in window]) * 1e3
    t = np.array([s[0] for s in samples])
    rss = np.array([s[1] for s in samples], dtype=np.float64) / 2**20
    slope = float(np.polyfit(t / 60.0, rss, 1)[0]) if len(t) >= 3 else math.nan
    settled = [s for s in samples if s[0] >= min(args.interval, t[-1] / 2)] or samples
    rss_growth = (settled[-1][1] - settled[0][1]) / 2**20
    st = col.status
    r: dict[str, Any] = {
        "kind": "soak",
        "duration_s": wall1 - wall0,
        "frequency_hz": args.frequency,
        "beams": round(270.0 / args.step) + 1,
        "lines_msgs": len(window),
        "lost_scans": lost,
        "seq_gaps": seq_gaps,
        "scan_counter_gaps": counter_gaps,
        "counter_restarts": counter_restarts,
        "latency_ms": {
            "p50": float(np.percentile(lat, 50)),
            "p99": float(np.percentile(lat, 99)),
            "max": float(lat.max()),
        },
        "daemon_cpu_pct": 100.0 * (cpu1 - cpu0) / (wall1 - wall0),
        "rss_mb": {
            "first": float(rss[0]),
            "last": float(rss[-1]),
            "max": float(rss.max()),
            "growth_after_first_interval": rss_growth,
            "slope_mb_per_min": slope,
        },
        "threads": {"first": samples[0][2], "last": samples[-1][2],
                    "max": max(s[2] for s in samples)},
        "fds": {"first": samples[0][3], "last": samples[-1][3],
                "max": max(s[3] for s in samples)},
        "daemon": None
        if st is None
        else {"drops": dict(st.drops), "reconnects": st.reconnects, "scans_in": st.scans_in},
    }  # fmt: skip
    r["ok"] = bool(
        lost == 0
        and samples[-1][2] <= samples[0][2]
        and samples[-1][3] <= samples[0][3]
        and rss_growth < args.rss_tolerance_mb
    )
    return r


_SHORT = {
    "streaming": "stream",
    "backoff": "backoff",
    "connecting": "connect",
    "configuring": "config",
    "waiting_ready": "ready?",
    "opening": "open",
    "stopped": "stopped",
}


def _story(runs: Any, min_s: float = 0.0) -> str:
    return " > ".join(f"{_SHORT.get(st, st)} {sec:.2f}" for st, sec in runs if sec >= min_s)


def loss_bounded(r: Any, edge: int = 3) -> bool:
    """The fault row lost only what the outage (or the damaged telegrams) cost: the scans missing
    by the device scan counters fit in the delivery gaps (the outage) or the damaged telegrams,
    plus the counted mailbox drops and the scans the sensor itself could not send (a full output
    queue on a slow link), and every scan lost at the subscriber is such a counter gap (``edge``
    scans for the window edges)."""
    sensor = int(getattr(r, "sensor_dropped", 0))
    return bool(
        r.counter_lost <= max(r.outage_scans, r.corrupt_telegrams) + r.mailbox_drops + sensor + edge
        and r.lost <= r.counter_lost + edge
    )


def fault_matrix(names: list[str], duration: float, out: IO[str] = sys.stdout) -> list[Any]:
    """Run and print the fault matrix (one :class:`~harness.faultmatrix.FaultResult` per fault)."""
    from harness import faultmatrix

    rows = []
    print(
        f"{'fault':<19}{'start s':>8}{'prod':>6}{'lost':>6}{'ctr':>5}{'mbox':>5}{'outage':>7}"
        f"{'gap s':>7}{'reconn':>7}{'corrupt':>8}{'tmo':>5}  {'bounded':<8}end state  "
        "what the driver did (state s, in order)",
        file=out,
        flush=True,
    )
    for name in names:
        r = faultmatrix.run_fault(name, duration)
        rows.append(r)
        did = _story(r.states)
        if r.startup_s > 0.6:
            did = f"[start-up: {_story(r.startup_states, 0.005)}] {did}"
        print(
            f"{r.fault:<19}{r.startup_s:>8.2f}{r.produced:>6}{r.lost:>6}{r.counter_lost:>5}"
            f"{r.mailbox_drops:>5}{r.outage_scans:>7}{r.longest_gap_s:>7.2f}{r.reconnects:>7}"
            f"{r.corrupt_telegrams:>8}{r.timeouts:>5}  {'yes' if loss_bounded(r) else 'NO':<8}"
            f"{r.state:<10} {did}",
            file=out,
            flush=True,
        )
    print(
        "  prod: scans the device measured in the window; lost: prod - lines delivered; ctr: scans"
        " missing by the device scan counters of the scan messages received (the device counts"
        " from 0 again at each measurement start, i.e. after a reconnect: that gap is counted"
        " from the arrival times); mbox: scans the"
        " daemon dropped (counted in status); outage: scans due in delivery gaps > 3 periods;"
        " bounded: ctr <= max(outage, corrupt) + mbox + sensor drops (a full output queue) + 3"
        " and lost <= ctr + 3; open: the driver's"
        " start-up (connect, login, configure)",
        file=out,
    )
    return rows


def run(args: argparse.Namespace) -> int:
    if args.faults:
        import logging
        from dataclasses import asdict

        logging.getLogger().setLevel(logging.ERROR)

        from harness import faultmatrix

        names = args.only or list(faultmatrix.FAULTS)
        unknown = [n for n in names if n not in faultmatrix.FAULTS]
        if unknown:
            raise ConfigError(f"unknown fault {unknown[0]!r}: use {', '.join(faultmatrix.FAULTS)}")
        if args.json:
            for name in names:
                r = faultmatrix.run_fault(name, args.fault_duration)
                print(json.dumps(asdict(r) | {"state_s": r.state_seconds()}), flush=True)
        else:
            fault_matrix(names, args.fault_duration)
        return 0
    if not (math.isfinite(args.duration) and args.duration > 0):
        raise ConfigError("--duration must be a positive number of seconds")
    if not args.json:
        print(f"scanseg bench soak: {args.duration:g} s at {args.frequency:g} Hz", flush=True)
    r = soak(args)
    if args.json:
        print(json.dumps(r))
        return 0
    lat, rss = r["latency_ms"], r["rss_mb"]
    print(f"  {r['duration_s']:.0f} s, {r['lines_msgs']} lines messages, lost {r['lost_scans']} "
          f"(seq gaps {r['seq_gaps']}, counter gaps {r['scan_counter_gaps']})")  # fmt: skip
    print(f"  latency p50 {lat['p50']:.2f}  p99 {lat['p99']:.2f}  max {lat['max']:.2f} ms; "
          f"daemon CPU {r['daemon_cpu_pct']:.1f} %")  # fmt: skip
    print(f"  RSS {rss['first']:.1f} -> {rss['last']:.1f} MB (max {rss['max']:.1f}, "
          f"{rss['slope_mb_per_min']:+.3f} MB/min); threads {r['threads']['first']} -> "
          f"{r['threads']['last']}; fds {r['fds']['first']} -> {r['fds']['last']}")  # fmt: skip
    if r["daemon"]:
        print(f"  daemon drops {r['daemon']['drops']}, reconnects {r['daemon']['reconnects']}")
    print(f"  {'OK' if r['ok'] else 'NOT OK'}")
    return 0
