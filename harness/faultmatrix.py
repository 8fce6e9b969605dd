"""Fault matrix: the serve pipeline against the fake LMS100 with one injected fault at a time.

For each fault the fake sensor (in this process, loopback TCP, short boot delays) runs with that
``--fault`` spec, the daemon's pipeline (exactly what ``scanseg serve`` builds: driver ->
mailbox -> segmenter -> zenoh publishers) streams from it, and a zenoh subscriber here counts
the lines messages. Over ``duration`` seconds after the first lines:

- ``startup_s``: from starting the pipeline to the first lines (connect, login, configure,
  start; faults at start-up such as ``refuse`` and ``sfa`` show here);
- ``produced``: scans the device measured (fake sensor counter), ``delivered``: lines messages the
  subscriber got for them (those still in flight at the window's end included: a slow link or a
  stall leaves a backlog), ``lost = produced - delivered``;
- ``outage_scans``: scans due during the gaps between deliveries longer than 3 scan periods,
  i.e. what an outage of that length costs; ``lost - outage_scans`` is what was lost outside the
  outages (about 0 when only the outage is lost; +-2 for the window edges);
- the daemon's status at the end: state, reconnects, the driver's corrupt-telegram, timeout and
  lost-scan counters, mailbox drops; ``recovered``: lines arrived in the last second;
- ``counter_lost``: scans missing between the scan messages received, by the device's scan
  counter (the fake LMS100, like the LMS111, counts from 0 at every measurement start, so a gap
  across a reconnect is counted from the arrival times);
- ``states`` / ``startup_states``: the driver's states (streaming, backoff, connecting,
  configuring, waiting_ready; ``opening`` while ``open()`` runs its start-up) sampled every 5 ms,
  as (state, seconds) runs in order.

``scanseg bench soak --faults`` prints the matrix with the states (harness/soak.py).

``python -m harness.faultmatrix [--duration S] [--only NAME] [--json]`` prints the table.
"""

from __future__ import annotations

import argparse
import itertools
import json
import logging
import sys
import threading
import time
from dataclasses import asdict, dataclass

import msgpack
import zenoh

from service.cli.demo import free_port
from service.config import SensorSettings
from service.zenoh_config import ZenohSettings, open_session

#: name -> (fault spec, device dialect); faults fire about 1 s into the stream (scan 50)
FAULTS: dict[str, tuple[str | None, str]] = {
    "none": (None, "a"),
    "disconnect": ("disconnect:after=50,count=1", "a"),
    "disconnect-rst": ("disconnect:after=50,count=1,rst", "a"),
    "stall-3s": ("stall:seconds=3,after=50,count=1", "a"),
    "garbage": ("garbage:every=10", "a"),
    "corrupt-checksum-b": ("corrupt-checksum:every=25", "b"),
    "corrupt-frame-a": ("corrupt-checksum:every=25", "a"),
    "slow-write": ("slow-write:bytes_per_s=150000", "a"),
    "partial-writes": ("partial-writes:max=1024", "a"),
    "refuse-2s": ("refuse:seconds=2,at=0", "a"),
    "sfa-startup": ("sfa:command=LMCstartmeas,count=2", "a"),
    "dialect-change": ("dialect:after=50,to=b", "a"),
    "restart": ("restart:after=50,down=0.5,count=1", "a"),
}

FAST = {"warmup": 0.05, "spinup": 0.05, "respin": 0.05, "first_scan_delay": 0.02}
RATE_HZ = 50.0
#: s to wait after a row's window for the scans still in flight (see ``_drained``)
DRAIN_S = 2.0


@dataclass(frozen=True)
class FaultResult:
    fault: str
    spec: str | None
    dialect: str
    duration_s: float
    startup_s: float
    produced: int
    delivered: int
    lost: int
    outage_scans: int
    longest_gap_s: float
    state: str
    reconnects: int
    corrupt_telegrams: int
    timeouts: int
    driver_lost_scans: int
    mailbox_drops: int
    recovered: bool
    fired: int
    error: str | None
    #: scans missing between the scan messages received, by the device's 16-bit scan counter (a
    #: counter that went back is a device restart: its gap is counted from the arrival times)
    counter_lost: int = 0
    counter_restarts: int = 0
    #: what the driver did over the measured window: (state, seconds) runs in order, sampled
    #: every 5 ms from the driver's stats (streaming, backoff, connecting, configuring, ...)
    states: tuple[tuple[str, float], ...] = ()
    #: the same from starting the pipeline to the first lines (start-up faults show here)
    startup_states: tuple[tuple[str, float], ...] = ()
    #: the driver's counters at the end (sopas_errors, connects, device_restarts, ...)
    source_stats: dict[str, object] | None = None
    #: scans the fake sensor made but never sent over the window: its output queue was full (a
    #: link slower than the scans); they show as device counter gaps
    sensor_dropped: int = 0

    def state_seconds(self) -> dict[str, float]:
        """Total seconds per driver state over the window."""
        out: dict[str, float] = {}
        for state, sec in self.states:
            out[state] = out.get(state, 0.0) + sec
        return out

    def story(self) -> str:
        """The state runs as text, e.g. ``streaming 1.02 > backoff 0.09 > ... > streaming 4.1``."""
        return " > ".join(f"{st} {sec:.2f}" for st, sec in self.states)

    def startup_story(self) -> str:
        return " > ".join(f"{st} {sec:.2f}" for st, sec in self.startup_states)


class StateSampler:
    """Samples ``pipeline.source.stats.state`` every ``period`` s in a thread; :meth:`runs`
    gives the (state, seconds) runs between two monotonic times."""

    def __init__(self, pipeline: object, period: float = 0.005) -> None:
        self._pipeline = pipeline
        self._period = period
        self._samples: list[tuple[float, str]] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="state sampler", daemon=True)

    def __enter__(self) -> StateSampler:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(2.0)

    def _run(self) -> None:
        while not self._stop.wait(self._period):
            source = getattr(self._pipeline, "source", None)
            stats = getattr(source, "stats", None) if source is not None else None
            state = str(getattr(stats, "state", "opening")) if stats is not None else "opening"
            self._samples.append((time.monotonic(), state))

    def runs(self, t0: float, t1: float) -> tuple[tuple[str, float], ...]:
        out: list[list[object]] = []
        prev = t0
        for t, state in list(self._samples):
            if t < t0:
                continue
            if t > t1:
                break
            if out and out[-1][0] == state:
                out[-1][1] = float(out[-1][1]) + (t - prev)  # type: ignore[arg-type]
            else:
                out.append([state, t - prev])
            prev = t
        return tuple((str(a), float(b)) for a, b in out)  # type: ignore[arg-type]


def counter_loss(scans: list[tuple[float, int]]) -> tuple[int, int]:
    """``(lost, restarts)`` from ``(arrival s, scan_counter)`` pairs in arrival order."""
    lost = restarts = 0
    period = 1.0 / RATE_HZ
    for (ta, a), (tb, b) in itertools.pairwise(scans):
        d = (b - a) % 65536
        if d == 0 or d >= 32768:
            restarts += 1
            lost += max(0, round((tb - ta) / period) - 1)
        else:
            lost += d - 1
    return lost, restarts


def _drained(
    counters: list[tuple[float, int]],
    lock: threading.Lock,
    c0: int | None,
    produced: int,
    t1: float,
) -> float:
    """When the last scan produced in the window arrived: the first scan message whose device
    counter is ``produced`` past ``c0`` (the last counter before the window), waited for up to
    :data:`DRAIN_S`. A slow link or a stall leaves scans in flight at the window's end; their
    lines count as delivered, the scans produced after the window do not. ``t1`` when the
    counters restarted or no such scan came in time (the window's end, as measured)."""
    if c0 is None or produced <= 0:
        return t1
    deadline = time.monotonic() + DRAIN_S
    seen = 0
    while True:
        with lock:
            new = counters[seen:]
            seen = len(counters)
        for t, c in new:
            d = (c - c0) % 65536
            if d >= 32768:
                return t1  # the counter went back: the device restarted
            if d >= produced:
                return max(t, t1)  # before t1: nothing was in flight
        if time.monotonic() > deadline:
            return t1
        time.sleep(0.01)


def run_fault(name: str, duration: float = 6.0, warmup_timeout: float = 20.0) -> FaultResult:
    """One row of the matrix (see the module docstring)."""
    from fakesensor.server import FakeSensor
    from service.cli.serve import build_pipeline

    spec, dialect = FAULTS[name]
    fs = FakeSensor(faults=[spec] if spec else [], dialect=dialect, **FAST)  # type: ignore[arg-type]
    fs.start()
    time.sleep(0.1)  # past the (short) warm-up, so every row starts from a ready device
    ep = f"tcp/127.0.0.1:{free_port()}"
    daemon = open_session(ZenohSettings(listen=(ep,)), "serve")
    client = open_session(ZenohSettings(connect=(ep,)), "echo")
    arrivals: list[float] = []
    lock = threading.Lock()
    first = threading.Event()
    first_scan = threading.Event()  # the window needs a scan counter to start from

    def on_lines(_sample: zenoh.Sample) -> None:  # hand-off only: the time of arrival
        with lock:
            arrivals.append(time.monotonic())
        first.set()

    counters: list[tuple[float, int]] = []  # (arrival, device scan counter) of scan messages

    def on_scan(sample: zenoh.Sample) -> None:
        c = int(msgpack.unpackb(sample.payload.to_bytes(), raw=False)["scan_counter"])
        with lock:
            counters.append((time.monotonic(), c))
        first_scan.set()

    client.declare_subscriber("scanseg/fm/lines", zenoh.handlers.Callback(on_lines))
    client.declare_subscriber("scanseg/fm/scan", zenoh.handlers.Callback(on_scan))
    sensor = SensorSettings(name="fm", url=f"tcp://127.0.0.1:{fs.ports[0]}", dialect="auto")
    pipeline = build_pipeline(daemon, sensor, allow_config_writes=False)
    sampler = StateSampler(pipeline)
    try:
        sampler.__enter__()
        started = time.monotonic()
        pipeline.start()
        # the lines of a scan are published before its scan message: wait for both, so that
        # the window starts from a known device counter (else what is in flight at its end
        # cannot be waited for, and counts as lost)
        if not (first.wait(warmup_timeout) and first_scan.wait(warmup_timeout)):
            raise RuntimeError(f"{name}: no lines and scans within {warmup_timeout:g} s")
        with lock:
            start_index = len(arrivals)
            window_start = arrivals[0]
            c0 = counters[-1][1] if counters else None
        t0 = time.monotonic()
        st0 = fs.stats()
        time.sleep(duration)
        st1 = fs.stats()
        produced = st1.scans_produced - st0.scans_produced
        sensor_dropped = st1.scans_dropped - st0.scans_dropped
        t1 = time.monotonic()
        status = pipeline.status()
        t_end = _drained(counters, lock, c0, produced, t1)
    finally:
        sampler.__exit__()
        pipeline.stop(timeout=2.0)
        client.close()
        daemon.close()
        fired = sum(fs.faults.snapshot().values())
        fs.close()
    with lock:
        window = [t for t in arrivals[start_index:] if t <= t_end]
        scans = [(t, c) for t, c in counters if t0 <= t <= t1]
    counter_lost, restarts = counter_loss(scans)
    times = [t0, *window, t1]
    gaps = [b - a for a, b in itertools.pairwise(times)]
    period = 1.0 / RATE_HZ
    outage = sum(round(g / period) - 1 for g in gaps if g > 3 * period)
    src = status.source or {}
    return FaultResult(
        fault=name,
        spec=spec,
        dialect=dialect,
        duration_s=t1 - t0,
        startup_s=window_start - started,
        produced=produced,
        delivered=len(window),
        lost=produced - len(window),
        outage_scans=int(outage),
        longest_gap_s=max(gaps) if gaps else 0.0,
        state=status.state,
        reconnects=status.reconnects,
        corrupt_telegrams=int(src.get("corrupt_telegrams", 0) or 0),
        timeouts=int(src.get("timeouts", 0) or 0),
        driver_lost_scans=int(src.get("lost_scans", 0) or 0),
        mailbox_drops=int(status.drops.get("mailbox", 0)),
        recovered=bool(window) and window[-1] > t1 - 1.0,
        fired=fired,
        error=status.error,
        counter_lost=counter_lost,
        counter_restarts=restarts,
        states=sampler.runs(t0, t1),
        startup_states=sampler.runs(started, window_start),
        source_stats=dict(src),
        sensor_dropped=int(sensor_dropped),
    )


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--duration", type=float, default=6.0, help="s measured per fault")
    parser.add_argument("--only", action="append", choices=tuple(FAULTS), help="(repeatable)")
    parser.add_argument("--json", action="store_true", help="one JSON object per fault")


def run(args: argparse.Namespace) -> int:
    names = args.only or list(FAULTS)
    header = (
        f"{'fault':<20}{'start ms':>9}{'produced':>9}{'lost':>6}{'outage':>7}{'gap ms':>8}"
        f"{'reconn':>7}{'corrupt':>8}{'tmo':>5}{'mbox':>5}  state      recovered"
    )
    if not args.json:
        print(header)
    for name in names:
        r = run_fault(name, args.duration)
        if args.json:
            print(json.dumps(asdict(r)), flush=True)
            continue
        print(
            f"{r.fault:<20}{r.startup_s * 1e3:>9.0f}{r.produced:>9}{r.lost:>6}{r.outage_scans:>7}"
            f"{r.longest_gap_s * 1e3:>8.0f}{r.reconnects:>7}{r.corrupt_telegrams:>8}"
            f"{r.timeouts:>5}{r.mailbox_drops:>5}  {r.state:<10} {r.recovered}",
            flush=True,
        )
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m harness.faultmatrix", description=__doc__)
    add_arguments(parser)
    logging.basicConfig(level=logging.ERROR)
    return run(parser.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
