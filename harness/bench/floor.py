"""The floor of ``bench pipeline``: a bare zenoh hop between two processes, nothing else.

A publisher process (``python -m harness.bench.floor --listen EP --keys K[,K...] --sizes L,S
--frequency HZ --duration S [--mirrors P:D[,P:D...]]``) puts, for each key ``K``, a payload of ``L``
bytes on ``K/lines`` (priority DATA_HIGH, express) and then one of ``S`` bytes on ``K/scan``
(priority DATA; none when ``S`` is 0), every ``1 / HZ`` s, congestion control DROP: the daemon's
publishers and order, without a sensor, decoding or segmentation. All keys at once, or with
``--mirrors`` key ``i`` at ``P`` ms past the start and then every ``1 / HZ`` s times ``1 + D`` ppm,
as the fake sensors of ``bench pipeline --phases`` scan. The first 16 bytes of each payload are the
host time just before the put (float64 Unix s) and the key's sequence number (uint64), little-
endian; the rest is zeros. It prints ``ready`` once every key's lines has a subscriber, then
publishes for ``S`` seconds (or until SIGTERM) and exits.

:class:`Floor` runs it and subscribes here (a session of its own), the way the pipeline benchmark
subscribes to the daemon: the callback takes the receive time and the header only. ``bench
pipeline`` runs it beside the chain, over the same window, so that both see the same load;
:func:`measure_floor` runs it alone.
"""

from __future__ import annotations

import argparse
import struct
import subprocess
import sys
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
    lines_size, scan_size = (int(x) for x in args.sizes.split(","))
    lines_size = max(HEADER.size, lines_size)
    scan_size = max(HEADER.size, scan_size) if scan_size else 0  # 0: no scan payloads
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
    scan_pad = bytes(scan_size - HEADER.size) if scan_size else b""
    mirrors = _parse_mirrors(args.mirrors, len(pubs))
    offsets = [phase_ms / 1e3 for phase_ms, _ in mirrors]
    periods = [(1.0 + ppm * 1e-6) / args.frequency for _, ppm in mirrors]
    t0 = time.monotonic()
    end = t0 + args.duration
    seqs = [0] * len(pubs)
    pack = HEADER.pack
    while True:  # the key due first (the lowest index among keys due together)
        due, i = min((t0 + offsets[j] + seqs[j] * periods[j], j) for j in range(len(pubs)))
        if due >= end:
            break
        left = due - time.monotonic()
        if left > 0:
            time.sleep(left)
        lines, scan = pubs[i]
        lines.put(pack(time.time(), seqs[i]) + lines_pad)
        if scan_size:
            scan.put(pack(time.time(), seqs[i]) + scan_pad)
        seqs[i] += 1
    session.close()
    return 0


def _parse_mirrors(text: str | None, n: int) -> list[tuple[float, float]]:
    """``P:D,...`` (ms, ppm per key) -> ``n`` pairs; none given: all ``(0, 0)``."""
    if not text:
        return [(0.0, 0.0)] * n
    pairs = [tuple(float(x) for x in item.split(":")) for item in text.split(",")]
    if len(pairs) != n or any(len(p) != 2 for p in pairs):
        raise SystemExit(f"--mirrors needs {n} PHASE_MS:DRIFT_PPM pairs, got {text!r}")
    return [(p[0], p[1]) for p in pairs]


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m harness.bench.floor", description=__doc__)
    p.add_argument("--listen", required=True)
    p.add_argument("--keys", required=True, help="key prefixes, comma-separated")
    p.add_argument("--sizes", required=True, help="LINES_BYTES,SCAN_BYTES")
    p.add_argument("--frequency", type=float, default=50.0)
    p.add_argument("--duration", type=float, required=True)
    p.add_argument("--mirrors", help="PHASE_MS:DRIFT_PPM per key, comma-separated")
    return _publish(p.parse_args(argv))


class Floor:
    """One floor run: :meth:`start` launches the publisher and subscribes (returns once it
    publishes), :meth:`open_window` / :meth:`close_window` bound the measured time,
    :meth:`stop` ends it, :meth:`result` gives the numbers of the window."""

    def __init__(
        self,
        keys: list[str],
        lines_bytes: int,
        scan_bytes: int,
        *,
        frequency: float,
        mirrors: list[tuple[float, float]] | None = None,
    ) -> None:
        self.keys = keys
        self.mirrors = mirrors
        self.lines_bytes = lines_bytes
        self.scan_bytes = scan_bytes
        self.frequency = frequency
        self._got: dict[str, list[FloorSample]] = {k: [] for k in keys}
        self._proc: subprocess.Popen[bytes] | None = None
        self._session: Any = None
        self._subs: list[Any] = []
        self._t = (0.0, 0.0)  # window, host Unix s
        self._cpu = (0.0, 0.0, 0.0, 0.0)  # cpu0, wall0, cpu1, wall1

    def _callback(self, key: str) -> Any:
        out = self._got[key]

        def cb(sample: Any) -> None:  # zenoh thread: stamp, take the header, return
            recv = time.time()
            sent, seq = HEADER.unpack(sample.payload.to_bytes()[: HEADER.size])
            out.append(FloorSample(recv, sent, seq))

        return cb

    def start(self, max_duration: float) -> None:
        import zenoh

        from service.cli.demo import free_port
        from service.zenoh_config import ZenohSettings, open_session

        ep = f"tcp/127.0.0.1:{free_port()}"
        argv = [sys.executable, "-m", "harness.bench.floor", "--listen", ep]
        argv += ["--keys", ",".join(self.keys)]
        argv += ["--sizes", f"{self.lines_bytes},{self.scan_bytes}"]
        argv += ["--frequency", f"{self.frequency:g}", "--duration", f"{max_duration:g}"]
        if self.mirrors is not None:
            argv += ["--mirrors", ",".join(f"{p:.6f}:{d:.6f}" for p, d in self.mirrors)]
        self._proc = subprocess.Popen(argv, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE)
        self._session = open_session(ZenohSettings(connect=(ep,)), "echo")
        cb = zenoh.handlers.Callback
        for k in self.keys:
            self._subs.append(self._session.declare_subscriber(f"{k}/lines", cb(self._callback(k))))
            if self.scan_bytes:
                self._subs.append(
                    self._session.declare_subscriber(f"{k}/scan", cb(lambda _s: None))
                )
        assert self._proc.stdout is not None
        line = self._proc.stdout.readline().decode(errors="replace").strip()
        if line != "ready":
            self.stop()
            raise ScansegError(f"the floor publisher did not start: {line or 'no output'}")

    def open_window(self) -> None:
        from harness.bench.pipeline import cpu_seconds

        assert self._proc is not None
        self._t = (time.time(), 0.0)
        self._cpu = (cpu_seconds(self._proc.pid), time.monotonic(), 0.0, 0.0)

    def close_window(self) -> None:
        from harness.bench.pipeline import cpu_seconds

        assert self._proc is not None
        self._t = (self._t[0], time.time())
        self._cpu = (*self._cpu[:2], cpu_seconds(self._proc.pid), time.monotonic())

    def stop(self) -> None:
        for s in self._subs:
            s.undeclare()
        self._subs.clear()
        if self._session is not None:
            self._session.close()
            self._session = None
        if self._proc is not None and self._proc.poll() is None:
            self._proc.terminate()
            try:
                self._proc.wait(5.0)
            except subprocess.TimeoutExpired:
                self._proc.kill()
                self._proc.wait()

    def samples(self) -> list[FloorSample]:
        """Every key's lines payloads sent in the window, in send order."""
        t0, t1 = self._t
        return sorted(
            (x for v in self._got.values() for x in v if t0 <= x.sent < t1), key=lambda x: x.sent
        )

    def result(self) -> dict[str, Any]:
        """``latency_ms`` (``p50`` / ``p90`` / ``p99`` / ``max`` over every key's lines
        payloads sent in the window), ``messages``, ``lost`` (sequence gaps),
        ``publisher_cpu_pct`` (% of a core), the payload sizes and the window's length."""
        import numpy as np

        t0, t1 = self._t
        window = {k: [x for x in v if t0 <= x.sent < t1] for k, v in self._got.items()}
        lat = np.array([x.recv - x.sent for v in window.values() for x in v]) * 1e3
        if lat.size == 0:
            raise ScansegError("no floor payload arrived during the measurement")
        lost = 0
        for v in window.values():
            seqs = sorted(x.seq for x in v)
            lost += seqs[-1] - seqs[0] + 1 - len(seqs) if seqs else 0
        p50, p90, p99 = np.percentile(lat, [50, 90, 99])
        cpu0, wall0, cpu1, wall1 = self._cpu
        return {
            "latency_ms": {"p50": float(p50), "p90": float(p90), "p99": float(p99)}
            | {"max": float(lat.max())},
            "messages": int(lat.size),
            "lost": int(lost),
            "publisher_cpu_pct": 100.0 * (cpu1 - cpu0) / (wall1 - wall0),
            "lines_bytes": int(self.lines_bytes),
            "scan_bytes": int(self.scan_bytes),
            "duration_s": wall1 - wall0,
        }


def measure_floor(
    keys: list[str],
    lines_bytes: int,
    scan_bytes: int,
    *,
    frequency: float,
    duration: float,
    settle: float = 1.0,
    mirrors: list[tuple[float, float]] | None = None,
) -> dict[str, Any]:
    """A floor run of its own: ``settle`` s, then ``duration`` s measured (see
    :meth:`Floor.result`)."""
    floor = Floor(keys, lines_bytes, scan_bytes, frequency=frequency, mirrors=mirrors)
    try:
        floor.start(settle + duration + 5.0)
        time.sleep(settle)
        floor.open_window()
        time.sleep(duration)
        floor.close_window()
        time.sleep(0.3)
    finally:
        floor.stop()
    return floor.result()


def paired_overhead_ms(
    chain: list[tuple[float, float]], floor: list[FloorSample], within_s: float = 0.005
) -> dict[str, float | int]:
    """Each chain message's latency (``(stamp, recv)`` host s) less that of the floor payload
    sent nearest to its stamp (at most ``within_s`` away), ms: ``p50`` / ``p99`` / ``max`` and
    ``n`` pairs. A host stall delays both messages of a pair, so this difference moves less
    with the machine's load than the difference of two separate percentiles does."""
    import numpy as np

    if not chain or not floor:
        return {"p50": float("nan"), "p99": float("nan"), "max": float("nan"), "n": 0}
    sent = np.array([x.sent for x in floor])
    f_lat = np.array([x.recv - x.sent for x in floor])
    stamp = np.array([c[0] for c in chain])
    c_lat = np.array([c[1] - c[0] for c in chain])
    i = np.clip(np.searchsorted(sent, stamp), 1, len(sent) - 1)
    left_closer = (stamp - sent[i - 1]) < (sent[i] - stamp)
    j = np.where(left_closer, i - 1, i)
    ok = np.abs(sent[j] - stamp) <= within_s
    if not ok.any():
        return {"p50": float("nan"), "p99": float("nan"), "max": float("nan"), "n": 0}
    d = (c_lat[ok] - f_lat[j[ok]]) * 1e3
    p50, p99 = np.percentile(d, [50, 99])
    return {"p50": float(p50), "p99": float(p99), "max": float(d.max()), "n": int(ok.sum())}


if __name__ == "__main__":
    sys.exit(main())
