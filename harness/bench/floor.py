"""The floor of ``bench pipeline``: a bare zenoh hop between two processes, nothing else.

A publisher process (``python -m harness.bench.floor --listen EP --keys K[,K...] --sizes L,S
--frequency HZ --duration S``) puts, for each key ``K``, a payload of ``L`` bytes on ``K/lines``
(priority DATA_HIGH, express) and then one of ``S`` bytes on ``K/scan`` (priority DATA), every
``1 / HZ`` s, congestion control DROP: the daemon's publishers and order, without a sensor,
decoding or segmentation. The first 16 bytes of each payload are the host time just before the
put (float64 Unix s) and a sequence number (uint64), little-endian; the rest is zeros. It prints
``ready`` once every key's lines has a subscriber, then publishes for ``S`` seconds and exits.

:func:`measure_floor` runs it and subscribes here, the way the pipeline benchmark subscribes to
the daemon: the callback takes the receive time and the header only.
"""

from __future__ import annotations

import argparse
import struct
import subprocess
import sys
import threading
import time
from dataclasses import dataclass
from typing import Any

from scanseg.errors import ScansegError

#: the payload header: put time (float64 Unix s), sequence number (uint64)
HEADER = struct.Struct("<dQ")


@dataclass(frozen=True)
class FloorSample:
    """One floor lines payload: ``recv`` / ``sent`` host Unix s, ``seq``."""

    recv: float
    sent: float
    seq: int


def _publish(args: argparse.Namespace) -> int:
    import zenoh

    from service.zenoh_config import ZenohSettings, open_session

    keys = [k for k in args.keys.split(",") if k]
    lines_size, scan_size = (max(HEADER.size, int(x)) for x in args.sizes.split(","))
    session = open_session(ZenohSettings(listen=(args.listen,)), "serve")
    drop = zenoh.CongestionControl.DROP
    pubs = [
        (
            session.declare_publisher(
                f"{k}/lines",
                congestion_control=drop,
                priority=zenoh.Priority.DATA_HIGH,
                express=True,
            ),
            session.declare_publisher(
                f"{k}/scan", congestion_control=drop, priority=zenoh.Priority.DATA
            ),
        )
        for k in keys
    ]
    deadline = time.monotonic() + 30.0
    while not all(p.matching_status.matching for p, _ in pubs):
        if time.monotonic() > deadline:
            print("no subscriber", flush=True)
            return 1
        time.sleep(0.01)
    print("ready", flush=True)
    lines_pad = bytes(lines_size - HEADER.size)
    scan_pad = bytes(scan_size - HEADER.size)
    period = 1.0 / args.frequency
    t_next = time.monotonic()
    end = t_next + args.duration
    seq = 0
    pack = HEADER.pack
    while t_next < end:
        left = t_next - time.monotonic()
        if left > 0:
            time.sleep(left)
        for lines, scan in pubs:
            lines.put(pack(time.time(), seq) + lines_pad)
            scan.put(pack(time.time(), seq) + scan_pad)
        seq += 1
        t_next += period
    session.close()
    return 0


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m harness.bench.floor", description=__doc__)
    p.add_argument("--listen", required=True)
    p.add_argument("--keys", required=True, help="key prefixes, comma-separated")
    p.add_argument("--sizes", required=True, help="LINES_BYTES,SCAN_BYTES")
    p.add_argument("--frequency", type=float, default=50.0)
    p.add_argument("--duration", type=float, required=True)
    return _publish(p.parse_args(argv))


def measure_floor(
    keys: list[str],
    lines_bytes: int,
    scan_bytes: int,
    *,
    frequency: float,
    duration: float,
    settle: float = 1.0,
) -> dict[str, Any]:
    """Run the floor publisher for ``settle + duration`` s and measure the hop; a map with
    ``latency_ms`` (``p50`` / ``p90`` / ``p99`` / ``max`` over every key's lines payloads),
    ``messages``, ``lost`` (gaps in the sequence numbers), ``publisher_cpu_pct`` (% of a core)
    and the payload sizes."""
    import numpy as np
    import zenoh

    from harness.bench.pipeline import cpu_seconds
    from service.cli.demo import free_port
    from service.zenoh_config import ZenohSettings, open_session

    ep = f"tcp/127.0.0.1:{free_port()}"
    argv = [sys.executable, "-m", "harness.bench.floor", "--listen", ep, "--keys", ",".join(keys)]
    argv += ["--sizes", f"{lines_bytes},{scan_bytes}", "--frequency", f"{frequency:g}"]
    argv += ["--duration", f"{settle + duration + 0.5:g}"]
    got: dict[str, list[FloorSample]] = {k: [] for k in keys}
    lock = threading.Lock()

    def on_lines(key: str) -> Any:
        out = got[key]

        def cb(sample: Any) -> None:  # zenoh thread: stamp, take the header, return
            recv = time.time()
            sent, seq = HEADER.unpack(sample.payload.to_bytes()[: HEADER.size])
            with lock:
                out.append(FloorSample(recv, sent, seq))

        return cb

    proc = subprocess.Popen(argv, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE)
    session = open_session(ZenohSettings(connect=(ep,)), "echo")
    try:
        cb = zenoh.handlers.Callback
        subs = [session.declare_subscriber(f"{k}/lines", cb(on_lines(k))) for k in keys]
        subs += [session.declare_subscriber(f"{k}/scan", cb(lambda _s: None)) for k in keys]
        assert proc.stdout is not None
        line = proc.stdout.readline().decode(errors="replace").strip()
        if line != "ready":
            raise ScansegError(f"the floor publisher did not start: {line or 'no output'}")
        time.sleep(settle)
        t_start, cpu0, wall0 = time.time(), cpu_seconds(proc.pid), time.monotonic()
        time.sleep(duration)
        t_end, cpu1, wall1 = time.time(), cpu_seconds(proc.pid), time.monotonic()
        time.sleep(0.3)
        for s in subs:
            s.undeclare()
    finally:
        session.close()
        try:
            proc.wait(10.0)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    window = {k: [x for x in v if t_start <= x.sent < t_end] for k, v in got.items()}
    lat = np.array([x.recv - x.sent for v in window.values() for x in v]) * 1e3
    if lat.size == 0:
        raise ScansegError("no floor payload arrived during the measurement")
    lost = 0
    for v in window.values():
        seqs = sorted(x.seq for x in v)
        lost += seqs[-1] - seqs[0] + 1 - len(seqs) if seqs else 0
    p50, p90, p99 = np.percentile(lat, [50, 90, 99])
    return {
        "latency_ms": {"p50": float(p50), "p90": float(p90), "p99": float(p99)}
        | {"max": float(lat.max())},
        "messages": int(lat.size),
        "lost": int(lost),
        "publisher_cpu_pct": 100.0 * (cpu1 - cpu0) / (wall1 - wall0),
        "lines_bytes": int(lines_bytes),
        "scan_bytes": int(scan_bytes),
        "duration_s": wall1 - wall0,
    }


if __name__ == "__main__":
    sys.exit(main())
