"""One sensor's pipeline: the source's scans -> segmentation -> publishers, plus a 1 Hz status
thread.

``handoff="inline"`` (the default): the acquisition thread decodes, segments and publishes each
scan itself, lines first, then the scan message, then the optional outputs; no thread hand-off on
the critical path (``bench pipeline``, two 30 s runs: the ``handoff`` stage took p50 0.10 ms and
p99 2.6 to 2.8 ms of a scan's time, inline 0.01 / 0.06 to 0.4 ms; README, Performance). Scans
that arrive while one is being segmented wait in the socket and are all processed, oldest first.

``handoff="thread"``: the acquisition thread only reads scans and drops them into
a bounded latest-wins :class:`Mailbox` that a segmentation worker empties; when the worker is
still busy and the mailbox is full (``queue``, 8 scans by default) it keeps the newest and
counts the oldest it dropped (``drops["mailbox"]``).

Every put uses congestion control DROP, so a slow subscriber cannot stall the path. The time each
scan spends in each stage (receive, decode, hand-off, segment, encode, put) is kept for the
status (``stages_ms``).
"""

from __future__ import annotations

import logging
import os
import resource
import threading
import time
from collections import deque
from collections.abc import Callable, Sequence
from typing import Any, Generic, TypeVar

import numpy as np

from driver.scan import Scan
from scanseg.errors import ScansegError
from segmenter import Segmenter
from service import schema
from service.config import DEFAULT_QUEUE, HANDOFFS
from service.lines_packer import LinesPacker
from service.publisher import SensorPublisher
from service.sources import Source, as_dict

log = logging.getLogger(__name__)

T = TypeVar("T")


#: s the status thread waits, once its period is up, for the worker to finish a scan
REPORT_WAIT_S = 0.25


class Mailbox(Generic[T]):
    """A bounded hand-off where the newest items win: it holds at most ``depth`` items, and
    :meth:`put` never blocks (beyond a short lock); when full it drops the oldest and counts it
    in ``dropped``. :meth:`get` hands items out oldest first.

    ``depth`` 1 is a pure latest-wins slot. The pipeline uses
    :data:`service.config.DEFAULT_QUEUE` (8): scans that arrive back to back (one TCP read, or a
    host stall of up to ~140 ms at 50 Hz) are all segmented (at about 1 ms each the worker
    catches up within a period), and a worker that falls behind for good still sees only the
    newest few.
    """

    def __init__(self, depth: int = 1) -> None:
        if depth < 1:
            raise ValueError(f"mailbox depth must be >= 1, got {depth}")
        self.depth = depth
        self._cond = threading.Condition()
        self._items: deque[T] = deque()
        self._closed = False
        self.dropped = 0

    def put(self, item: T) -> bool:
        """Leave ``item``; False if the box was full (its oldest item was dropped, counted) or
        is closed (``item`` is dropped, counted)."""
        with self._cond:
            if self._closed:
                self.dropped += 1
                return False
            items = self._items
            full = len(items) >= self.depth
            if full:
                items.popleft()
                self.dropped += 1
            items.append(item)
            self._cond.notify()
        return not full

    def get(self, timeout: float | None = None) -> T | None:
        """The oldest item held; waits up to ``timeout`` s (None: until one comes or the box
        closes). Returns None on timeout or once closed and empty."""
        with self._cond:
            items = self._items
            if not items and not self._closed:
                self._cond.wait_for(lambda: items or self._closed, timeout)
            if not items:
                return None
            return items.popleft()

    def close(self) -> None:
        """Wake the taker; items still in the box are delivered first."""
        with self._cond:
            self._closed = True
            self._cond.notify_all()

    @property
    def closed(self) -> bool:
        return self._closed

    def __len__(self) -> int:
        return len(self._items)


class ProcessMeter:
    """CPU (process time / wall time since the previous call; 1.0 = one core) and RSS (bytes)."""

    def __init__(self) -> None:
        self._wall = time.monotonic()
        self._cpu = time.process_time()

    def cpu(self) -> float:
        wall, cpu = time.monotonic(), time.process_time()
        dw = wall - self._wall
        share = (cpu - self._cpu) / dw if dw > 0 else 0.0
        self._wall, self._cpu = wall, cpu
        return share

    @staticmethod
    def rss_bytes() -> int:
        try:
            with open("/proc/self/statm", "rb") as f:
                return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")
        except (OSError, ValueError, IndexError):  # not Linux: the peak is the best we have
            return int(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss) * 1024


def percentiles_ms(samples: Sequence[float] | np.ndarray) -> dict[str, float]:
    """``{"p50", "p99", "max", "n"}`` of latencies given in seconds, in milliseconds."""
    a = np.asarray(samples, dtype=np.float64)
    if a.size == 0:
        return {"p50": float("nan"), "p99": float("nan"), "max": float("nan"), "n": 0}
    p50, p99, top = quantiles(a.reshape(-1, 1))
    return {"p50": p50[0] * 1e3, "p99": p99[0] * 1e3, "max": top[0] * 1e3, "n": int(a.size)}


def quantiles(a: np.ndarray) -> tuple[list[float], list[float], list[float]]:
    """Per column of ``a`` ``(n, k)`` (n >= 1): the 50th and 99th percentiles (numpy's linear
    interpolation) and the maximum. One ``np.partition`` instead of ``np.percentile``, whose
    Python layers cost about 0.1 ms a call after the status thread's one-second sleep."""
    n = a.shape[0]
    ranks = []
    for q in (0.50, 0.99):
        lo = int(q * (n - 1))
        ranks += [lo, min(lo + 1, n - 1)]
    part = np.partition(a, sorted({*ranks, n - 1}), axis=0)
    out = []
    for j, q in enumerate((0.50, 0.99)):
        lo, hi = part[ranks[2 * j]], part[ranks[2 * j + 1]]
        t = q * (n - 1) - ranks[2 * j]
        out.append((lo + (hi - lo) * t).tolist())
    return out[0], out[1], part[n - 1].tolist()


#: the stages of one scan's path through the daemon, in order (see :class:`StageMeter`)
STAGES = ("receive", "decode", "handoff", "segment", "encode", "put")


class StageMeter:
    """The seconds the last ``window`` scans spent in each of :data:`STAGES`: a preallocated
    ``(window, 6)`` float64 ring written once per scan (no allocation, no lock; a status read
    may see one row half written, which moves a percentile by nothing that matters).

    ``receive``: read returned -> the codec starts on the telegram (bytes waiting behind other
    telegrams of the same read); ``decode``: framing, payload decode and conversion to a
    :class:`~driver.scan.Scan`; ``handoff``: scan ready -> segmentation starts (0 inline);
    ``segment``; ``encode``: the lines message's msgpack; ``put``: the zenoh put of the lines.
    """

    def __init__(self, window: int = 1000) -> None:
        self._rows = np.zeros((window, len(STAGES)), dtype=np.float64)
        self._i = 0
        self.count = 0

    def add(self, stages: tuple[float, float, float, float, float, float]) -> None:
        self._rows[self._i] = stages
        self._i = (self._i + 1) % len(self._rows)
        self.count += 1

    def percentiles_ms(self) -> dict[str, dict[str, float]]:
        """``{stage: {"p50", "p99", "max", "n"}}`` in ms over the window (empty before a scan)."""
        n = min(self.count, len(self._rows))
        if n == 0:
            return {}
        p50, p99, top = quantiles(self._rows[:n])
        return {
            name: {"p50": p50[k] * 1e3, "p99": p99[k] * 1e3, "max": top[k] * 1e3, "n": n}
            for k, name in enumerate(STAGES)
        }


class Pipeline:
    """The pipeline of sensor ``name``: ``open_source()`` runs in the acquisition thread (it may
    do I/O and block while connecting); ``segment`` (its :meth:`~segmenter.Segmenter.rows` is
    what the pipeline calls) is swapped at run time by :meth:`set_segment`.

    ``publish_scans=False`` publishes only lines and status. ``latency_window`` scans make the
    latency percentiles of the status. ``on_exit(pipeline)`` runs in the acquisition thread when
    the source ends or fails (``pipeline.error`` says why). ``outputs`` (see
    :mod:`service.output`) get ``publish(scan, lines, seq)`` after the zenoh puts, in the worker
    thread; one that raises is logged, closed and dropped. They are closed in :meth:`join`.
    ``handoff`` and ``mailbox_depth`` (scans waiting at most, ``"thread"`` only): see the module
    docstring and :class:`Mailbox`.
    """

    def __init__(
        self,
        name: str,
        open_source: Callable[[], Source],
        publisher: SensorPublisher,
        segment: Segmenter,
        *,
        publish_scans: bool = True,
        status_period: float = 1.0,
        latency_window: int = 1000,
        on_exit: Callable[[Pipeline], None] | None = None,
        outputs: Sequence[Any] = (),
        mailbox_depth: int = DEFAULT_QUEUE,
        handoff: str = "inline",
    ) -> None:
        if handoff not in HANDOFFS:
            raise ValueError(f"handoff {handoff!r}: use one of {', '.join(HANDOFFS)}")
        self.name = name
        self.handoff = handoff
        self.publisher = publisher
        self.publish_scans = publish_scans
        self.status_period = status_period
        self.error: str | None = None
        self.exception: BaseException | None = None
        self.failed = False
        self._open_source = open_source
        self._segment = segment
        self._packer = LinesPacker(name)
        self._on_exit = on_exit
        self._outputs = list(outputs)
        self._source: Source | None = None
        self._mailbox: Mailbox[tuple[int, Scan, tuple[float, float, float] | None]] = Mailbox(
            mailbox_depth
        )
        self._stop = threading.Event()
        self._state = "starting"
        self._scans_in = 0
        self._lines_out = 0
        self._scans_out = 0
        self._segment_errors = 0
        self._latency: deque[float] = deque(maxlen=latency_window)
        self._segment_s: deque[float] = deque(maxlen=latency_window)
        self._stages = StageMeter(latency_window)
        self._status_seq = 0
        self._meter = ProcessMeter()
        self._last_rates = (time.monotonic(), 0, 0)
        self._scan_done = threading.Event()  # set by the worker after each scan
        self._scan_period = 0.0  # s, of the last scan (the status is made mid-gap)
        self._threads = [
            threading.Thread(target=self._acquire, name=f"acquire {name}", daemon=True),
            threading.Thread(target=self._report, name=f"status {name}", daemon=True),
        ]
        if handoff == "thread":
            self._threads.insert(
                1, threading.Thread(target=self._work, name=f"segment {name}", daemon=True)
            )
        self._started = False

    # -- control ---------------------------------------------------------------------------------

    def start(self) -> Pipeline:
        self._started = True
        for t in self._threads:
            t.start()
        return self

    def set_segment(self, segment: Segmenter) -> None:
        """Use ``segment`` from the next scan on (thread-safe)."""
        self._segment = segment

    def request_stop(self) -> None:
        """Ask the source to stop (returns at once; :meth:`join` waits)."""
        self._stop.set()
        self._scan_done.set()  # the status thread may be waiting for a scan
        source = self._source
        if source is not None:
            source.stop()

    def join(self, timeout: float = 1.5) -> bool:
        """Stop (if not yet asked), wait for the threads (sharing ``timeout`` s), publish a last
        status and undeclare the sensor's keys. True if every thread ended in time."""
        self.request_stop()
        deadline = time.monotonic() + timeout
        if self._started:
            self._threads[0].join(max(0.0, deadline - time.monotonic()))
            self._mailbox.close()
            for t in self._threads[1:]:
                t.join(max(0.0, deadline - time.monotonic()))
        ended = not any(t.is_alive() for t in self._threads)
        if self._state not in ("failed",):
            self._state = "stopped"
        self.publisher.put_status(self.status())
        self.publisher.close()
        if ended:
            for out in self._outputs:
                self._close_output(out)
            self._outputs.clear()
        return ended

    def stop(self, timeout: float = 1.5) -> bool:
        return self.join(timeout)  # which asks the source to stop first

    @property
    def running(self) -> bool:
        return self._threads[0].is_alive()

    @property
    def source(self) -> Source | None:
        return self._source

    # -- threads ---------------------------------------------------------------------------------

    def _acquire(self) -> None:
        try:
            source = self._open_source()
            self._source = source
            if self._stop.is_set():
                source.stop()
            timing = getattr(source, "last_scan_timing", None) is not None
            inline = self.handoff == "inline"
            for seq, scan in enumerate(source.scans()):
                self._scans_in += 1
                # (read done, parse start, scan ready) perf_counter s, or None
                t = source.last_scan_timing if timing else None  # type: ignore[attr-defined]
                if inline:
                    self._run_one(seq, scan, t)
                else:
                    self._mailbox.put((seq, scan, t))
                if self._stop.is_set():
                    source.stop()
                    break
            if not self._stop.is_set():
                self.error = "the sensor's scan stream ended"
        except Exception as exc:  # the source gave up: report it, keep the status going
            self.failed = True
            self.exception = exc
            self._state = "failed"
            self.error = f"{type(exc).__name__}: {exc}"
            if isinstance(exc, ScansegError | OSError):
                log.error("%s: %s", self.name, self.error)
            else:
                log.exception("%s: source failed", self.name)
        finally:
            self._mailbox.close()
            self._close_source()
            if self._on_exit is not None and not self._stop.is_set():
                self._on_exit(self)

    def _close_source(self) -> None:
        source = self._source
        close = getattr(source, "close", None)  # the driver's clean stop on the wire
        if close is not None:
            try:
                close()
            except Exception as exc:
                log.warning("%s: closing the sensor: %s", self.name, exc)

    def _work(self) -> None:
        while True:
            item = self._mailbox.get()
            if item is None:
                return
            self._run_one(*item)

    def _run_one(self, seq: int, scan: Scan, timing: tuple[float, float, float] | None) -> None:
        try:
            self._process(seq, scan, timing)
            self._scan_period = scan.scan_period
            if not len(self._mailbox):
                self._scan_done.set()
        except Exception:  # a bug on one scan must not silence the sensor for good
            if self._count_segment_error():
                log.exception("%s: scan %d failed (%d)", self.name, seq, self._segment_errors)

    def _count_segment_error(self) -> bool:
        """Count a scan that gave no lines; True when it is worth a log line (1st, every 1000th)."""
        self._segment_errors += 1
        return self._segment_errors == 1 or self._segment_errors % 1000 == 0

    def _process(self, seq: int, scan: Scan, timing: tuple[float, float, float] | None) -> None:
        name, pub = self.name, self.publisher
        pc = time.perf_counter
        t0 = pc()
        try:
            rows = self._segment.rows(scan.ranges, scan.angles)
        except ScansegError as exc:
            rows = None
            if self._count_segment_error():
                log.warning("%s: segmentation failed (%d): %s", name, self._segment_errors, exc)
        t1 = pc()
        if rows is not None:  # lines first: their latency is what subscribers wait for
            self._segment_s.append(t1 - t0)
            payload = self._packer.pack(rows, scan, seq)
            t2 = pc()
            ok = pub.put_lines(payload)
            t3 = pc()
            if ok:
                self._latency.append(time.time() - scan.stamp)
                if timing is not None and timing[0] > 0.0:
                    t_read, t_parse, t_ready = timing  # the stages, in the order of STAGES
                    spans = (t_parse - t_read, t_ready - t_parse, t0 - t_ready, t1 - t0, t2 - t1)
                    self._stages.add((*spans, t3 - t2))
            self._lines_out += 1
        if self.publish_scans and pub.scan_wanted():
            pub.put_scan(schema.ScanMsg.pack(scan, name, seq))
            self._scans_out += 1
        if rows is None or not self._outputs:
            return
        lines = rows.lines()
        for out in tuple(self._outputs):
            try:
                out.publish(scan, lines, seq)
            except Exception:
                log.exception("%s: output %s failed; closing it", name, type(out).__name__)
                self._outputs.remove(out)
                self._close_output(out)

    def _close_output(self, out: Any) -> None:
        try:
            out.close()
        except Exception:
            log.exception("%s: closing output %s failed", self.name, type(out).__name__)

    def _report(self) -> None:
        # a status is made half a scan period after the worker finished a scan (or after
        # REPORT_WAIT_S without one): its GIL turns and cold cache then fall in the middle of
        # the gap between two scans, not into a scan's path (one scan in 50 would otherwise pay
        # for it: that is the p99). Mid-gap, not right after the scan: with several sensors in
        # phase the others' scans are still on their way right after this one's
        while not self._stop.wait(self.status_period):
            self._scan_done.clear()
            if self._scan_done.wait(min(REPORT_WAIT_S, self.status_period)):
                self._stop.wait(min(0.5 * self._scan_period, REPORT_WAIT_S))
            if self._stop.is_set():
                break
            try:
                self.publisher.put_status(self.status())
            except Exception:  # a status must never take the pipeline down
                log.exception("%s: status failed", self.name)

    # -- status ----------------------------------------------------------------------------------

    def status(self) -> schema.StatusMsg:
        """A status snapshot; rates and CPU are over the time since the previous call."""
        source = self._source
        stats = as_dict(source.stats) if source is not None else None
        identity = as_dict(source.identity) if source is not None else None
        now = time.monotonic()
        t_prev, in_prev, out_prev = self._last_rates
        scans_in, lines_out = self._scans_in, self._lines_out
        dt = now - t_prev
        self._last_rates = (now, scans_in, lines_out)
        state = self._state
        if state not in ("failed", "stopped") and stats is not None:
            state = str(stats.get("state", "running"))
        error = self.error or (stats or {}).get("last_error")
        drops = {
            "mailbox": self._mailbox.dropped,
            "publish": self.publisher.put_errors,
            "segment_errors": self._segment_errors,
            "source_lost": int((stats or {}).get("lost_scans", 0) or 0),
        }
        self._status_seq += 1
        return schema.StatusMsg(
            sensor=self.name,
            seq=self._status_seq,
            stamp=time.time(),
            state=state,
            device=identity,
            config=self.publisher.config.snapshot(),
            scans_in_hz=(scans_in - in_prev) / dt if dt > 0 else 0.0,
            lines_out_hz=(lines_out - out_prev) / dt if dt > 0 else 0.0,
            scans_in=scans_in,
            lines_out=lines_out,
            drops=drops,
            reconnects=int((stats or {}).get("reconnects", 0) or 0),
            latency_ms=percentiles_ms(np.fromiter(self._latency, np.float64)),
            segment_ms=percentiles_ms(np.fromiter(self._segment_s, np.float64)),
            stages_ms=self._stages.percentiles_ms(),
            cpu=self._meter.cpu(),
            rss_bytes=ProcessMeter.rss_bytes(),
            source=stats or {},
            error=None if error is None else str(error),
            device_health=None if stats is None else stats.get("device_health"),
        )
