"""Pipeline end to end: fake sensor -> scanseg serve -> zenoh -> a subscriber in this process.

``scanseg bench pipeline [--duration S] [--frequency 50] [--resolution 0.5] [--step 0.5]
[--sensor URL] [--sensors N [--phases aligned|spread|sweep]] [--handoff inline|thread]
[--floor beside|after|none] [--subscribe all|lines] [--cpu-latency-us US] [--runs N] [--json]``
starts ``scanseg fakesensor`` (the office scene, walked; an OS-picked 127.0.0.1 port) and
``scanseg serve --sensor tcp://... --step 0.5 --listen tcp/127.0.0.1:PORT`` on it, each in its
own process (unless ``--sensor`` names a sensor for serve), and subscribes to
``<prefix>/lines``, ``<prefix>/scan`` and ``<prefix>/status`` here; ``--subscribe lines`` leaves
out ``<prefix>/scan``, as a localizer that takes only lines does (the daemon then packs and
sends no scan messages; the floor sends none either).
The zenoh callbacks only take the receive time and the bytes; a thread of their own decodes.
Measured over ``--duration`` seconds after the first lines and one settling second:

- latency, telegram received -> lines delivered: receive time here minus the message ``stamp``
  (the host time the daemon's driver received the scan's telegram; same host clock),
  p50 / p90 / p99 / max in ms;
- loss: ``lost_scans``, the device scan counters the window spans (unwrapped, from the lines
  messages' ``scan_counter``, or the scan messages' where lines carry none) minus the lines
  messages received for them; ``seq_gaps``, gaps in ``scan_seq`` (scans
  the daemon acquired whose lines never arrived); ``scan_counter_gaps``, gaps in the device's
  counter between consecutive acquired scans (lost before the daemon); the daemon's own drop
  counters from its last status;
- the daemon's CPU (utime + stime of ``/proc/<pid>/stat`` over wall time, % of one core) and
  resident memory (``VmRSS`` of ``/proc/<pid>/status``: first and last second, and the peak);
- how long the daemon took to exit after SIGTERM;
- where the daemon's time went: the per-stage p50 / p99 of its last status (``stages_ms``:
  receive, decode, handoff, segment, encode, put; see :class:`service.pipeline.StageMeter`).

``--sensors N`` starts N fake sensors and one serve with N ``[[sensor]]`` tables (CPU is also
given per sensor); ``--phases`` puts their mirrors in phase, so that every scan of each
arrives with the others' (the worst case, the default), spreads them over the period, or
lets them drift apart so that every relative phase comes by in the run (real sensors' phases
are independent and drift: over hours they meet every one). In the same invocation, the
**floor** (:mod:`harness.bench.floor`): a bare zenoh publisher process -> a subscriber here,
with the chain's mean lines and scan payload sizes (from the settling second), its rate and N
streams, over the same window as the chain (``--floor beside``, the default, so both see the
same load; ``after``: once the chain is done). The difference of the two at p50 / p99 / max,
and that less the daemon's segmentation p50, is the daemon's own overhead.

``--runs N`` measures N times in a row (each with its own fake sensors, serve and floor) and
adds the median, minimum and maximum of the figures a goal is set on (:data:`SUMMARY`), the
machine's load average as each run began (on a shared machine one run says little), and
whether the medians meet issue 16's goals (:data:`GOALS`).
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import os
import subprocess
import sys
import tempfile
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import IO, Any, TypeVar

import numpy as np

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
from service.config import add_duration_argument, add_frequency_argument, add_resolution_argument
from service.cpu_latency import current_limit_us

#: the daemon's sensor name (keys under scanseg/bench)
NAME = "bench"
#: seconds after the first lines message before the window opens (imports, first connections)
SETTLE_S = 1.0
#: s after a lines message before the subscriber decodes what came (scans are 20 ms apart)
DRAIN_DELAY_S = 0.006

_M = TypeVar("_M")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_duration_argument(
        parser, default=30.0, help="measured seconds (default 30; issue 4's figure: 600)"
    )
    add_frequency_argument(parser, default=50.0, help="Hz")
    add_resolution_argument(parser, default=0.5, help="deg")
    parser.add_argument(
        "--step", type=float, default=0.5, help="output step, deg (default 0.5: 541 beams)"
    )
    parser.add_argument("--method", default="hybrid", help="segmentation method (default hybrid)")
    parser.add_argument(
        "--dialect",
        choices=("a", "b"),
        default="a",
        help="the fake sensor's CoLa dialect (default a, the LMS100's factory setting)",
    )
    parser.add_argument(
        "--sensor",
        metavar="URL",
        default=None,
        help="sensor for serve (default: a scanseg fakesensor started here)",
    )
    parser.add_argument(
        "--cpu-latency-us",
        type=int,
        default=None,
        metavar="US",
        help="run serve with --cpu-latency-us US (default: without; see serve --help)",
    )
    parser.add_argument(
        "--warmup",
        type=float,
        default=60.0,
        metavar="S",
        help="s to wait for the first lines once serve has compiled its kernels (default 60)",
    )
    parser.add_argument(
        "--replay",
        metavar="FILE",
        default=None,
        help="the fake sensor(s) replay this capture at --frequency instead of simulating the "
        "office walked (a simulated scan costs the fake sensor ~20-30 %% of a core at 50 Hz, "
        "a replayed one ~5-8 %%: the machine stays quieter with several sensors)",
    )
    parser.add_argument(
        "--sensors",
        type=int,
        default=1,
        metavar="N",
        help="N fake sensors in one serve (one config, one process; default 1)",
    )
    parser.add_argument(
        "--phases",
        choices=("aligned", "spread", "sweep"),
        default="aligned",
        help="with --sensors N: the fake sensors' mirrors in phase, every scan sent at the same "
        "moment (the worst case, default); spread over the scan period (1/N apart); or drifting "
        "apart so that each pair passes through every relative phase during --duration (what "
        "independent sensors do over hours)",
    )
    parser.add_argument(
        "--handoff",
        choices=("inline", "thread"),
        default=None,
        help="serve --handoff (default: serve's)",
    )
    parser.add_argument(
        "--prewarm-ms",
        type=float,
        default=None,
        metavar="MS",
        help="serve --prewarm-ms (default: serve's; 0: no warm-up before each scan)",
    )
    parser.add_argument(
        "--floor",
        choices=("beside", "after", "none"),
        default="beside",
        help="the floor, a bare zenoh hop with the chain's payloads: beside the chain over the "
        "same window (default: both see the same load), after it, or none",
    )
    parser.add_argument(
        "--subscribe",
        choices=("all", "lines"),
        default="all",
        help="what the subscriber here takes: lines, scans and status (default), or lines and "
        "status only, as a localizer does (the daemon then sends no scan messages, the floor "
        "no scan payloads)",
    )
    parser.add_argument(
        "--runs",
        type=int,
        default=1,
        metavar="N",
        help="measure N times in a row and add the median (min to max) of the main figures "
        "(default 1)",
    )
    parser.add_argument("--json", action="store_true", help="one JSON object instead of a table")


# --- /proc ------------------------------------------------------------------------------------


def cpu_seconds(pid: int) -> float:
    """utime + stime of process ``pid`` (s), from ``/proc/<pid>/stat``."""
    with open(f"/proc/{pid}/stat", "rb") as f:
        raw = f.read().decode()
    fields = raw[raw.rindex(")") + 2 :].split()  # after "pid (comm) ", starting at field 3
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")  # fields 14, 15


def rss_bytes(pid: int) -> int:
    """``VmRSS`` of process ``pid`` (bytes), from ``/proc/<pid>/status``."""
    with open(f"/proc/{pid}/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) * 1024
    raise ScansegError(f"/proc/{pid}/status has no VmRSS")


# --- the subscriber ---------------------------------------------------------------------------


@dataclass(frozen=True)
class Received:
    """One lines message: ``recv`` / ``stamp`` host Unix s, ``scan_seq``, line count."""

    recv: float
    stamp: float
    scan_seq: int
    n_lines: int


class Collector:
    """Callbacks only append ``(receive time, bytes)``; :meth:`drain` decodes (another thread)
    and keeps only what the numbers need (a 10-minute run must not hold every payload)."""

    def __init__(self) -> None:
        self._lines_in: deque[tuple[float, bytes]] = deque()
        self._scans_in: deque[bytes] = deque()
        self._status_in: deque[bytes] = deque(maxlen=1)
        self.lines: list[Received] = []
        self.counters: dict[int, int] = {}  # scan seq -> device scan counter
        self.status: schema.StatusMsg | None = None
        self.errors = 0
        #: lines / scan messages received and their bytes (the floor's payload sizes)
        self.lines_count = self.lines_bytes = self.scans_count = self.scan_bytes = 0
        self.first = threading.Event()
        #: set by every lines message: the decoder runs a few ms after it, between two scans
        self.arrived = threading.Event()

    def on_lines(self, sample: Any) -> None:  # zenoh thread: stamp, copy, hand off
        recv, payload = time.time(), sample.payload.to_bytes()
        self._lines_in.append((recv, payload))
        self.lines_count += 1
        self.lines_bytes += len(payload)
        self.first.set()
        self.arrived.set()

    def on_scan(self, sample: Any) -> None:
        payload = sample.payload.to_bytes()
        self._scans_in.append(payload)
        self.scans_count += 1
        self.scan_bytes += len(payload)

    def on_status(self, sample: Any) -> None:
        self._status_in.append(sample.payload.to_bytes())

    def drain(self, limit: int = 64) -> int:
        """Decode up to ``limit`` messages of each kind (short GIL holds); returns how many."""
        n = 0
        while self._lines_in and n < limit:
            recv, payload = self._lines_in.popleft()
            n += 1
            m = self._unpack(schema.unpack_lines, payload)
            if m is not None:
                self.lines.append(Received(recv, m.stamp, m.scan_seq, len(m.lines)))
                if m.scan_counter is not None:
                    self.counters[m.scan_seq] = m.scan_counter
        k = 0
        while self._scans_in and k < limit:
            k += 1
            s = self._unpack(schema.unpack_scan, self._scans_in.popleft())
            if s is not None:
                self.counters[s.seq] = s.scan_counter
        while self._status_in:
            st = self._unpack(schema.unpack_status, self._status_in.popleft())
            if st is not None:
                self.status = st
        return n + k

    def _unpack(self, unpack: Callable[[bytes], _M], payload: bytes) -> _M | None:
        """``unpack(payload)``, or ``None`` (counted in ``errors``) when it is no message."""
        try:
            return unpack(payload)
        except schema.SchemaError:
            self.errors += 1
            return None

    @property
    def pending(self) -> bool:
        return bool(self._lines_in or self._scans_in or self._status_in)


#: the largest counter step (scans) read as a 16-bit wrap when the counter drops numerically;
#: a bigger one is a restart (41248 -> 0 after a reconnect is not 24288 lost scans)
MAX_WRAP_STEP = 3000


def loss(lines: list[Received], counters: dict[int, int]) -> tuple[int, int, int, int]:
    """``(lost_scans, seq_gaps, scan_counter_gaps, counter_restarts)`` of a window's lines
    messages and the ``scan seq -> scan_counter`` map of the scan messages (16-bit counters).

    ``seq_gaps``: missing ``scan_seq`` values between received lines (scans the daemon acquired
    whose lines never arrived). ``scan_counter_gaps``: counter steps of 2..32767 between scans with
    consecutive ``seq`` (scans lost between sensor and daemon). A step of 0 or backwards (32768 and
    more modulo 2**16), or a numeric drop that is not a wrap (from below ``65536 -``
    :data:`MAX_WRAP_STEP`), is a ``counter_restart`` (the device began a new measurement, e.g.
    after a reconnect; what it lost meanwhile is unknown) and counts as one step.
    ``lost_scans``: the counter steps the window spans (first to last scan with a known counter)
    plus one, minus the lines messages received for them."""
    if not lines:
        return 0, 0, 0, 0
    seqs = sorted({x.scan_seq for x in lines})
    seq_gaps = sum(b - a - 1 for a, b in itertools.pairwise(seqs))
    known = sorted(s for s in counters if seqs[0] <= s <= seqs[-1])
    if len(known) < 2:
        return seq_gaps, seq_gaps, 0, 0
    span = 0
    counter_gaps = 0
    restarts = 0
    for a, b in itertools.pairwise(known):
        ca, cb = counters[a], counters[b]
        d = (cb - ca) % 65536
        if d == 0 or d >= 32768 or (cb < ca and d > MAX_WRAP_STEP):
            restarts += 1
            d = b - a  # as many steps as scans acquired in between
        elif b == a + 1 and d > 1:
            counter_gaps += d - 1
        span += d
    delivered = sum(1 for s in seqs if known[0] <= s <= known[-1])
    return max(0, span + 1 - delivered), seq_gaps, counter_gaps, restarts


def rss_growth_mb_per_h(samples: list[int], period_s: float = 1.0) -> float | None:
    """Least-squares slope of the second half of the RSS samples (bytes, one per ``period_s``)
    in MB per hour: memory that keeps growing once the daemon has warmed up; ``None`` with fewer
    than 10 samples in that half."""
    half = samples[len(samples) // 2 :]
    if len(half) < 10:
        return None
    t = np.arange(len(half), dtype=np.float64) * period_s
    slope = float(np.polyfit(t, np.asarray(half, dtype=np.float64), 1)[0])  # bytes per s
    return slope * 3600.0 / 2**20


# --- processes --------------------------------------------------------------------------------


def _wait_first_lines(
    serve: subprocess.Popen[bytes],
    serve_err: IO[bytes],
    collectors: Any,
    warmup: float,
    started: float,
) -> float:
    """Wait for serve's kernels (:func:`~harness.procs.wait_serve_ready`), then ``warmup`` s at
    most until every collector has its first lines message -> the s from ``started`` (serve's
    spawn, ``time.monotonic()``) until the kernels were ready. :class:`ScansegError` when serve
    exits or a wait runs out."""
    ready_s = wait_serve_ready(serve, serve_err, started, "bench pipeline")
    wait_first_lines(serve, serve_err, lambda s: all(c.first.wait(s) for c in collectors), warmup)
    return ready_s


def _warnings(f: IO[bytes], n: int = 8) -> list[str]:
    """The daemon's last ``n`` distinct WARNING / ERROR log lines (without their time stamps)."""
    f.flush()
    f.seek(0)
    seen: dict[str, None] = {}
    for line in f.read().decode(errors="replace").splitlines():
        for level in (" WARNING ", " ERROR "):
            if level in line:
                seen[level.strip() + " " + line.split(level, 1)[1].strip()] = None
    return list(seen)[-n:]


def _start_fakesensor(
    frequency: float,
    resolution: float,
    dialect: str,
    stderr: IO[bytes],
    replay: str | None = None,
    mirror: tuple[float, float] | None = None,
) -> tuple[subprocess.Popen[bytes], int]:
    """``scanseg fakesensor --port 0`` (the office walked, or ``--replay`` a recording at the
    configured frequency; ``mirror``: its ``--mirror-phase`` ms and ``--mirror-drift`` ppm); its
    port from the line it prints once it listens."""
    scans = ["--walk"] if replay is None else ["--replay", replay, "--pace", "frequency"]
    argv = ["fakesensor", "--port", "0", *scans, "--warmup", "0.2", "--spinup", "0.2"]
    argv += ["--dialect", dialect]
    if mirror is not None:
        argv += ["--mirror-phase", f"{mirror[0]:.6f}", "--mirror-drift", f"{mirror[1]:.6f}"]
    argv += ["--frequency", f"{frequency:g}", "--resolution", f"{resolution:g}"]
    proc = spawn_scanseg(argv, stderr=stderr)
    assert proc.stdout is not None
    line = proc.stdout.readline().decode(errors="replace")
    port = fakesensor_port(line)
    if port is None:
        stop_process(proc)
        why = line.strip() or stderr_tail(stderr)
        raise ScansegError(f"scanseg fakesensor did not start: {why}")
    return proc, port


def _mirrors(n_sensors: int, args: argparse.Namespace) -> list[tuple[float, float]] | None:
    """Each fake sensor's ``(--mirror-phase ms, --mirror-drift ppm)``: all in phase at 0
    (``aligned``); ``i / N`` of the period apart (``spread``); in phase at 0 and sensor ``i``
    ``i`` periods slower over ``--duration`` (``sweep``: sensors i and j pass through every
    relative phase ``|i - j|`` times). One sensor: ``None``, its own. The floor's streams
    follow the same schedule."""
    if n_sensors == 1:
        return None
    period_ms = 1000.0 / args.frequency
    phases = getattr(args, "phases", "aligned")
    if phases == "spread":
        return [(i * period_ms / n_sensors, 0.0) for i in range(n_sensors)]
    ppm = 1e3 * period_ms / args.duration if phases == "sweep" else 0.0
    return [(0.0, i * ppm) for i in range(n_sensors)]


# --- the run ----------------------------------------------------------------------------------


def _serve_config(urls: list[str], args: argparse.Namespace) -> str:
    """A TOML config with one ``[[sensor]]`` per URL (names bench1, bench2, ...)."""
    rows = []
    for i, url in enumerate(urls, 1):
        rows += [
            "[[sensor]]",
            f'name = "{NAME}{i}"',
            f'url = "{url}"',
            f"step = {args.step!r}",
            f'method = "{args.method}"',
            f"frequency = {args.frequency!r}",
            f"resolution = {args.resolution!r}",
        ]
        if args.handoff is not None:
            rows.append(f'handoff = "{args.handoff}"')
        if args.prewarm_ms is not None:
            rows.append(f"prewarm_ms = {args.prewarm_ms!r}")
        rows.append("")
    return "\n".join(rows)


def measure_chain(args: argparse.Namespace) -> dict[str, Any]:
    """The full chain, fake sensor(s) -> serve -> subscriber here; a JSON-ready map."""
    import zenoh

    from service.zenoh_config import ZenohSettings, open_session

    n_sensors = int(getattr(args, "sensors", 1) or 1)
    if n_sensors > 1 and args.sensor is not None:
        raise ConfigError("--sensors N starts N fake sensors: it does not go with --sensor")
    names = [NAME] if n_sensors == 1 else [f"{NAME}{i}" for i in range(1, n_sensors + 1)]
    collectors = {name: Collector() for name in names}
    mirrors = _mirrors(n_sensors, args)
    done = threading.Event()

    def consume() -> None:
        # decode in the quiet middle of a scan period (DRAIN_DELAY_S after a lines message), so
        # that the decoder never holds the GIL when the next lines message comes in: the
        # measurement must not add to what it measures
        first = collectors[names[0]]
        while not done.is_set():
            if first.arrived.wait(0.25):
                first.arrived.clear()
                if done.wait(DRAIN_DELAY_S):
                    break
            while sum(c.drain() for c in collectors.values()):
                time.sleep(0)
        while sum(c.drain() for c in collectors.values()):
            pass

    with (
        tempfile.TemporaryFile() as fake_err,
        tempfile.TemporaryFile() as serve_err,
        tempfile.NamedTemporaryFile("w", suffix=".toml") as conf,
    ):
        fakes: list[subprocess.Popen[bytes]] = []
        subs: list[Any] = []
        session = None
        serve = None
        consumer = threading.Thread(target=consume, name="bench decode", daemon=True)
        stop_s = ready_s = math.nan
        floor = None
        try:
            url = args.sensor
            urls = []
            if url is None:
                for i in range(n_sensors):
                    fake, port = _start_fakesensor(
                        args.frequency,
                        args.resolution,
                        args.dialect,
                        fake_err,
                        args.replay,
                        mirrors[i] if mirrors else None,
                    )
                    fakes.append(fake)
                    urls.append(f"tcp://127.0.0.1:{port}")
            else:
                urls = [url]
            ep = f"tcp/127.0.0.1:{free_port()}"
            if n_sensors == 1:
                argv = ["serve", "--sensor", urls[0], "--listen", ep, "--step", f"{args.step:g}"]
                argv += ["--method", args.method, "--name", NAME]
                if args.handoff is not None:
                    argv += ["--handoff", args.handoff]
                if args.prewarm_ms is not None:
                    argv += ["--prewarm-ms", f"{args.prewarm_ms:g}"]
                if not urls[0].startswith("synthetic:"):
                    argv += ["--frequency", f"{args.frequency:g}"]
                    argv += ["--resolution", f"{args.resolution:g}"]
            else:
                conf.write(_serve_config(urls, args))
                conf.flush()
                argv = ["serve", "--config", conf.name, "--listen", ep]
            if args.cpu_latency_us is not None:
                argv += ["--cpu-latency-us", str(args.cpu_latency_us)]
            spawned = time.monotonic()
            serve = spawn_scanseg(argv, stdout=subprocess.DEVNULL, stderr=serve_err)
            session = open_session(ZenohSettings(connect=(ep,)), "echo")
            cb = zenoh.handlers.Callback
            kinds = ("lines", "status") if _lines_only(args) else ("lines", "scan", "status")
            for name, c in collectors.items():
                prefix = schema.prefix_for(name)
                handlers = {"lines": c.on_lines, "scan": c.on_scan, "status": c.on_status}
                subs += [
                    session.declare_subscriber(f"{prefix}/{k}", cb(handlers[k])) for k in kinds
                ]
            consumer.start()
            ready_s = _wait_first_lines(serve, serve_err, collectors.values(), args.warmup, spawned)
            time.sleep(SETTLE_S)
            if getattr(args, "floor", "none") == "beside":
                from harness.bench.floor import Floor

                cs = collectors.values()
                floor = Floor(
                    [f"scanseg/floor{i}" for i in range(n_sensors)],
                    round(sum(c.lines_bytes for c in cs) / max(1, sum(c.lines_count for c in cs))),
                    round(sum(c.scan_bytes for c in cs) / max(1, sum(c.scans_count for c in cs))),
                    frequency=args.frequency,
                    mirrors=mirrors,
                )
                floor.start(args.duration + 4 * SETTLE_S + 10.0)
                time.sleep(SETTLE_S)
                floor.open_window()
            t_start = time.time()
            cpu0, wall0 = cpu_seconds(serve.pid), time.monotonic()
            rss: list[int] = []
            limit_us = current_limit_us()  # the machine's CPU latency limit while measured
            end = wall0 + args.duration
            while (now := time.monotonic()) < end:
                time.sleep(min(1.0, end - now))
                if serve.poll() is not None:
                    raise ScansegError(
                        f"scanseg serve died during the run (status {serve.returncode}): "
                        f"{stderr_tail(serve_err)}"
                    )
                rss.append(rss_bytes(serve.pid))
            cpu1, wall1 = cpu_seconds(serve.pid), time.monotonic()
            t_end = time.time()
            if floor is not None:
                floor.close_window()
            time.sleep(1.2)  # the window's last scans are on their way; a status after the window
            stop_s = stop_process(serve)
            for sub in subs:
                sub.undeclare()
        finally:
            if floor is not None:
                floor.stop()
            done.set()
            if consumer.is_alive():
                consumer.join(10.0)
            if session is not None:
                session.close()
            if serve is not None and serve.poll() is None:
                stop_s = stop_process(serve)
            for fake in fakes:
                stop_process(fake)
            warnings = _warnings(serve_err)
    duration = wall1 - wall0
    windows = {n: [x for x in c.lines if t_start <= x.stamp < t_end] for n, c in collectors.items()}
    window = [x for w in windows.values() for x in w]
    if not window or not all(windows.values()):
        raise ScansegError("no lines message arrived during the measurement (of some sensor)")
    lat = np.array([x.recv - x.stamp for x in window], dtype=np.float64) * 1e3
    p50, p90, p99 = np.percentile(lat, [50, 90, 99])
    losses = [loss(windows[n], collectors[n].counters) for n in names]
    lost, seq_gaps, counter_gaps, restarts = (sum(x[i] for x in losses) for i in range(4))
    beams = round(270.0 / args.step) + 1
    n_lines = sum(c.lines_count for c in collectors.values())
    n_scans = sum(c.scans_count for c in collectors.values())
    result: dict[str, Any] = {
        "kind": "pipeline",
        "sensor": url
        if args.sensor is not None
        else f"scanseg fakesensor ({_scans_of(args)}, CoLa-{args.dialect.upper()})",
        "sensors": n_sensors,
        "phases": getattr(args, "phases", "aligned") if n_sensors > 1 else None,
        "handoff": args.handoff or "serve's default",
        "subscribe": getattr(args, "subscribe", "all"),
        "prewarm_ms": args.prewarm_ms,
        "frequency_hz": args.frequency,
        "step_deg": args.step,
        "beams": beams,
        "method": args.method,
        "cpu_latency_us": args.cpu_latency_us,
        "cpu_latency_limit_us": limit_us,
        "duration_s": duration,
        "lines_msgs": len(window),
        "lines_per_s": len(window) / duration,
        "lines_per_scan": float(np.mean([x.n_lines for x in window])),
        "lines_bytes": round(sum(c.lines_bytes for c in collectors.values()) / max(1, n_lines)),
        "scan_bytes": round(sum(c.scan_bytes for c in collectors.values()) / max(1, n_scans)),
        "latency_ms": {"p50": float(p50), "p90": float(p90), "p99": float(p99)}
        | {"max": float(lat.max())},
        "lost_scans": lost,
        "seq_gaps": seq_gaps,
        "scan_counter_gaps": counter_gaps,
        "counter_restarts": restarts,
        "reordered": sum(_reordered(windows[n]) for n in names),
        "decode_errors": sum(c.errors for c in collectors.values()),
        "daemon_cpu_pct": 100.0 * (cpu1 - cpu0) / duration,
        "daemon_rss_mb": {
            "first": rss[0] / 2**20,
            "last": rss[-1] / 2**20,
            "max": max(rss) / 2**20,
            "growth_mb_per_h": rss_growth_mb_per_h(rss),
        },
        "ready_s": ready_s,
        "stop_s": stop_s,
        "daemon_warnings": warnings,
    }
    if floor is not None:
        from harness.bench.floor import paired_overhead_ms

        result["floor"] = floor.result() | {"when": "beside"}
        result["paired_overhead_ms"] = paired_overhead_ms(
            [(x.stamp, x.recv) for x in window], floor.samples(), 0.5 / args.frequency
        )
    statuses = [c.status for c in collectors.values() if c.status is not None]
    if statuses:
        st = statuses[0]
        result["daemon"] = {
            "drops": {k: sum(int(s.drops.get(k, 0)) for s in statuses) for k in st.drops},
            "reconnects": sum(s.reconnects for s in statuses),
            "scans_in": sum(s.scans_in for s in statuses),
            "lines_out": sum(s.lines_out for s in statuses),
            "latency_ms_to_publish": dict(st.latency_ms),
            "segment_ms": dict(st.segment_ms),
            "stages_ms": {k: dict(v) for k, v in st.stages_ms.items()},
            "source": {
                k: st.source.get(k) for k in ("corrupt_telegrams", "timeouts", "garbage_bytes")
            },
        }
    if n_sensors > 1:  # each sensor's own chain latency and daemon view (the table pools them)
        per = []
        for name in names:
            w = np.array([x.recv - x.stamp for x in windows[name]]) * 1e3
            c50, c99 = np.percentile(w, [50, 99])
            s = collectors[name].status
            per.append(
                {
                    "sensor": name,
                    "latency_ms": {"p50": float(c50), "p99": float(c99)},
                    "latency_ms_to_publish": {} if s is None else dict(s.latency_ms),
                    "segment_ms": {} if s is None else dict(s.segment_ms),
                }
            )
        result["per_sensor"] = per
    return result


def _lines_only(args: argparse.Namespace) -> bool:
    return getattr(args, "subscribe", "all") == "lines"


def _scans_of(args: argparse.Namespace) -> str:
    replay = getattr(args, "replay", None)
    return "office, walked" if replay is None else f"replaying {os.path.basename(replay)}"


def _reordered(lines: list[Received]) -> int:
    """Lines messages that arrived after one of a later scan."""
    top, n = -1, 0
    for x in lines:
        if x.scan_seq < top:
            n += 1
        top = max(top, x.scan_seq)
    return n


def measure(args: argparse.Namespace) -> dict[str, Any]:
    """The chain, then (unless ``--no-floor``) the floor with the chain's payload sizes, rate and
    number of streams, and their difference; a JSON-ready map."""
    if not sys.platform.startswith("linux"):
        raise ConfigError("bench pipeline reads /proc/<pid>: it runs on Linux only")
    sys.setswitchinterval(0.0005)  # callbacks here get the GIL within 0.5 ms, not 5 ms
    started = time.time()
    load = os.getloadavg()
    result = measure_chain(args)
    result["started_utc"] = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime(started))
    result["load_average"] = list(load)  # 1, 5 and 15 minutes, as the run began
    result["daemon_cpu_pct_per_sensor"] = result["daemon_cpu_pct"] / result["sensors"]
    seg = (result.get("daemon") or {}).get("segment_ms", {}).get("p50", math.nan)
    # segmentation's share, estimated as its p50 times the scans segmented per second
    result["daemon_cpu_pct_less_segment"] = (
        result["daemon_cpu_pct"] - 100.0 * result["lines_per_s"] * seg / 1e3
    ) / result["sensors"]
    mode = getattr(args, "floor", "none")
    if mode == "none":
        return result
    if mode == "after":
        from harness.bench.floor import measure_floor

        keys = [f"scanseg/floor{i}" for i in range(result["sensors"])]
        result["floor"] = measure_floor(
            keys,
            result["lines_bytes"],
            result["scan_bytes"],
            frequency=args.frequency,
            duration=args.duration,
            settle=SETTLE_S,
            mirrors=_mirrors(result["sensors"], args),
        ) | {"when": "after"}
    floor = result["floor"]
    chain, bare = result["latency_ms"], floor["latency_ms"]
    over = {k: chain[k] - bare[k] for k in ("p50", "p99", "max")}
    result["overhead_ms"] = over | {
        "segment_p50": seg,
        "p50_less_segment": over["p50"] - seg,
        "p99_less_segment": over["p99"] - seg,
    }
    return result


def table(r: dict[str, Any]) -> str:
    lat, rss = r["latency_ms"], r["daemon_rss_mb"]
    sensors = f"{r['sensors']} x " if r.get("sensors", 1) > 1 else ""
    if sensors and r.get("phases"):
        sensors += f"({r['phases']}) "
    rows = [
        f"scanseg bench pipeline: {sensors}{r['sensor']}, {r['frequency_hz']:g} Hz, "
        f"{r['beams']} beams (step {r['step_deg']:g} deg), {r['method']}, handoff "
        f"{r.get('handoff', 'inline')}, {r['duration_s']:.1f} s measured" + _latency_setting(r),
        f"  lines received       {r['lines_msgs']} ({r['lines_per_s']:.2f}/s), "
        f"{r['lines_per_scan']:.1f} lines/scan, {r['lines_bytes']} B "
        + (
            "(lines only subscribed: no scan messages)"
            if r.get("subscribe") == "lines"
            else f"(scan {r['scan_bytes']} B)"
        ),
        f"  chain: telegram -> subscriber   p50 {lat['p50']:.2f}  p90 {lat['p90']:.2f}  "
        f"p99 {lat['p99']:.2f}  max {lat['max']:.2f} ms",
    ]
    fl = r.get("floor")
    if fl is not None:
        b, o = fl["latency_ms"], r["overhead_ms"]
        rows += [
            f"  floor ({fl.get('when', '')} the chain): bare zenoh hop, same sizes and rate  "
            f"p50 {b['p50']:.2f}  "
            f"p90 {b['p90']:.2f}  p99 {b['p99']:.2f}  max {b['max']:.2f} ms "
            f"({fl['messages']} msgs, {fl['lost']} lost, publisher {fl['publisher_cpu_pct']:.1f} "
            "% of a core)",
            f"  chain - floor        p50 {o['p50']:+.2f}  p99 {o['p99']:+.2f}  "
            f"max {o['max']:+.2f} ms; less segmentation p50 ({o['segment_p50']:.2f} ms): p50 "
            f"{o['p50_less_segment']:+.2f}  p99 {o['p99_less_segment']:+.2f} ms",
        ]
        pr = r.get("paired_overhead_ms")
        if pr is not None and pr["n"]:
            rows.append(
                f"  paired, each lines message less the floor payload sent nearest it ({pr['n']}"
                f" pairs)  p50 {pr['p50']:+.2f}  p99 {pr['p99']:+.2f}  max {pr['max']:+.2f} ms"
            )
    rows += [
        f"  scans lost           {r['lost_scans']} (scan_seq gaps {r['seq_gaps']}, "
        f"scan_counter gaps {r['scan_counter_gaps']}, counter restarts {r['counter_restarts']})"
        f", reordered {r.get('reordered', 0)}",
        f"  daemon CPU           {r['daemon_cpu_pct']:.1f} % of one core"
        + (
            f" ({r['daemon_cpu_pct'] / r['sensors']:.1f} % per sensor)"
            if r.get("sensors", 1) > 1
            else ""
        )
        + (
            f"; per sensor less segmentation (its p50 x rate) "
            f"{r['daemon_cpu_pct_less_segment']:.1f} %"
            if "daemon_cpu_pct_less_segment" in r
            else ""
        ),
        f"  daemon RSS           first {rss['first']:.1f} MB, last {rss['last']:.1f} MB, "
        f"max {rss['max']:.1f} MB, second half {_growth(rss['growth_mb_per_h'])}",
    ]
    d = r.get("daemon")
    if d is not None:
        p = d["latency_ms_to_publish"]
        sg = d.get("segment_ms") or {}
        rows.append(
            f"  daemon counters      scans_in {d['scans_in']}, lines_out {d['lines_out']}, "
            f"drops {d['drops']}, reconnects {d['reconnects']}"
        )
        rows.append(
            f"  daemon, last {p.get('n', 0)} scans  telegram -> published "
            f"p50 {p.get('p50', math.nan):.2f} p99 {p.get('p99', math.nan):.2f} ms; "
            f"segmentation p50 {sg.get('p50', math.nan):.2f} p99 {sg.get('p99', math.nan):.2f} ms"
        )
        stages = d.get("stages_ms") or {}
        if stages:
            rows.append(
                "  stages p50/p99 ms    "
                + "  ".join(f"{k} {v['p50']:.3f}/{v['p99']:.3f}" for k, v in stages.items())
            )
    for ps in r.get("per_sensor", []):
        lp, pp = ps["latency_ms"], ps["latency_ms_to_publish"]
        rows.append(
            f"  sensor {ps['sensor']:<12} chain p50 {lp['p50']:.2f} p99 {lp['p99']:.2f} ms; "
            f"telegram -> published p50 {pp.get('p50', math.nan):.2f} "
            f"p99 {pp.get('p99', math.nan):.2f} ms"
        )
    rows.append(f"  serve start -> ready {r['ready_s']:.2f} s (kernels compiled or loaded)")
    rows.append(f"  SIGTERM -> exit      {r['stop_s'] * 1e3:.0f} ms")
    for w in r.get("daemon_warnings", []):
        rows.append(f"  daemon said          {w}")
    return "\n".join(rows)


def _latency_setting(r: dict[str, Any]) -> str:
    text = ""
    if r.get("prewarm_ms") is not None:
        text += f", serve --prewarm-ms {r['prewarm_ms']:g}"
    us = r.get("cpu_latency_us")
    if us is not None:
        text += f", serve --cpu-latency-us {us} (limit in force {r.get('cpu_latency_limit_us')} us)"
    return text


def _growth(x: float | None) -> str:
    return "-" if x is None else f"{x:+.1f} MB/h"


#: what ``--runs N`` summarises: (name, the path to the figure in a run's result, unit)
SUMMARY: tuple[tuple[str, tuple[str, ...], str], ...] = (
    ("over p50 less segmentation", ("overhead_ms", "p50_less_segment"), "ms"),
    ("over p99 less segmentation", ("overhead_ms", "p99_less_segment"), "ms"),
    ("chain p50", ("latency_ms", "p50"), "ms"),
    ("chain p99", ("latency_ms", "p99"), "ms"),
    ("floor p50", ("floor", "latency_ms", "p50"), "ms"),
    ("floor p99", ("floor", "latency_ms", "p99"), "ms"),
    ("daemon CPU per sensor", ("daemon_cpu_pct_per_sensor",), "%"),
    ("decode stage p50", ("daemon", "stages_ms", "decode", "p50"), "ms"),
    ("segment stage p50", ("daemon", "stages_ms", "segment", "p50"), "ms"),
)


#: issue 16's goals on those medians: (figure, the largest value that meets it)
GOALS: tuple[tuple[str, float], ...] = (
    ("over p50 less segmentation", 0.3),
    ("over p99 less segmentation", 1.0),
    ("daemon CPU per sensor", 5.0),
)


def _figure(r: dict[str, Any], path: tuple[str, ...]) -> float | None:
    """The finite number at ``path`` in the run ``r``, or None (missing, NaN)."""
    x: Any = r
    for key in path:
        if not isinstance(x, dict) or key not in x:
            return None
        x = x[key]
    return float(x) if isinstance(x, int | float) and math.isfinite(x) else None


def summarize(runs: list[dict[str, Any]]) -> dict[str, Any]:
    """The median, min and max over ``runs`` of each :data:`SUMMARY` figure that the runs have,
    the totals of lines messages, lost and reordered scans, and whether the medians meet
    :data:`GOALS` (and no scan was lost or reordered); a JSON-ready map."""
    figures: dict[str, Any] = {}
    for name, path, unit in SUMMARY:
        xs = [x for x in (_figure(r, path) for r in runs) if x is not None]
        if xs:
            figures[name] = {
                "median": float(np.median(xs)),
                "min": min(xs),
                "max": max(xs),
                "n": len(xs),
                "unit": unit,
            }
    lost = sum(int(r["lost_scans"]) for r in runs)
    reordered = sum(int(r.get("reordered", 0)) for r in runs)
    goals = []
    for name, bound in GOALS:
        if name in figures:
            x = figures[name]["median"]
            unit = figures[name]["unit"]
            goals.append({"goal": f"{name} <= {bound:g} {unit}", "value": x, "met": x <= bound})
    bad = lost + reordered
    goals.append({"goal": "no scan lost or reordered", "value": bad, "met": bad == 0})
    return {
        "runs": len(runs),
        "figures": figures,
        "goals": goals,
        "lines_msgs": sum(int(r["lines_msgs"]) for r in runs),
        "lost_scans": lost,
        "reordered": reordered,
        "load_average_1m": [r["load_average"][0] for r in runs if "load_average" in r],
    }


def summary_table(s: dict[str, Any]) -> str:
    """:func:`summarize`'s map as text."""
    loads = ", ".join(f"{x:.2f}" for x in s["load_average_1m"])
    rows = [f"over {s['runs']} runs (load average as each began: {loads}), median (min to max):"]
    for name, f in s["figures"].items():
        sign = "+" if name.startswith("over") else ""
        some = "" if f["n"] == s["runs"] else f" in {f['n']} runs"
        rows.append(
            f"  {name:<28} {f['median']:{sign}.2f} {f['unit']} ({f['min']:{sign}.2f} to "
            f"{f['max']:{sign}.2f}){some}"
        )
    rows.append(
        f"  lost / reordered scans       {s['lost_scans']} / {s['reordered']} of "
        f"{s['lines_msgs']} lines messages"
    )
    rows.append("issue 16's goals, on the medians:")
    for g in s["goals"]:
        v = g["value"]
        shown = f"{v:.3f}" if isinstance(v, float) else str(v)
        rows.append(f"  {g['goal']:<40} {'met' if g['met'] else 'not met'} ({shown})")
    return "\n".join(rows)


def run(args: argparse.Namespace) -> int:
    if not 1 <= args.runs <= 100:
        raise ConfigError("--runs must be 1..100")
    if not (math.isfinite(args.duration) and args.duration > 0):
        raise ConfigError("--duration must be a positive number of seconds")
    if not 1 <= args.sensors <= 16:
        raise ConfigError("--sensors must be 1..16")
    if not (math.isfinite(args.warmup) and args.warmup > 0):
        raise ConfigError("--warmup must be a positive number of seconds")
    from service.cli.serve import make_segment

    make_segment(args.method)  # a bad method is a usage error here, not a dead daemon
    runs = []
    for k in range(args.runs):
        runs.append(measure(args))
        if args.runs > 1 and not args.json:  # each run's table as it ends, the summary last
            print(f"run {k + 1} of {args.runs}, {runs[-1]['started_utc']}:", flush=True)
            print(table(runs[-1]), flush=True)
    if args.runs == 1:
        out, text = runs[0], table(runs[0])
    else:
        s = summarize(runs)
        out, text = {"kind": "pipeline runs", "summary": s, "runs": runs}, summary_table(s)
    print(json.dumps(schema.json_safe(out), allow_nan=False) if args.json else text)
    return 0
