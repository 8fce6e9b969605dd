"""``scanseg demo [--duration S] [--scene NAME] [--frequency 25|50] [--step DEG]``: the whole
stack on one machine, no hardware.

In one process: the fake LMS100 (:mod:`fakesensor`, a synthetic scene walked along its path) on an
OS-picked 127.0.0.1 port; the real service pipeline of ``scanseg serve`` (driver over TCP ->
segmentation -> zenoh publishers listening on a free loopback port); and a live view on a second
zenoh session that subscribes like any other client. On a terminal the view is a top-down plot of
each scan's points and lines with a status row, redrawn at up to 10 Hz (Ctrl-C or ``q`` quits);
without one it prints one plain line a second::

    t=1.0s scans=50 (50.0/s) lines/scan=12.3 latency p50=0.8ms p99=2.1ms drops=0

Latency is receive time - stamp (the host time the scan's telegram arrived at the driver).
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import logging
import math
import os
import signal
import socket
import sys
import threading
import time
from collections import Counter, deque
from collections.abc import Iterator
from typing import Any, TextIO

from scanseg.errors import ConfigError, ScansegError
from service import config as config_mod
from service.zenoh_config import ZenohSettings, open_session

NAME = "demo"
HELP = "fake sensor + service + live terminal view, one command, no hardware"

log = logging.getLogger("scanseg.demo")

#: the view's redraw period on a terminal (s): at most 10 Hz
FRAME_PERIOD_S = 0.1
#: the plain status period without a terminal (s)
PLAIN_PERIOD_S = 1.0


def add_arguments(parser: argparse.ArgumentParser) -> None:
    config_mod.add_duration_argument(parser)
    parser.add_argument(
        "--scene",
        default="office",
        help="built-in scene (office, corridor, hall, lab) or a JSON map file (default office)",
    )
    config_mod.add_frequency_argument(
        parser, default=None, help="scan frequency in Hz (default 50; 25 with --step 0.25)"
    )
    parser.add_argument(
        "--step",
        type=float,
        choices=config_mod.STEPS_DEG,
        default=0.5,
        metavar="DEG",
        help="output beam step: 1, 0.5 (default) or 0.25 deg",
    )
    parser.add_argument("--method", default="hybrid", help="segmentation method (default hybrid)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the scene's noise")
    parser.add_argument(
        "--plain", action="store_true", help="print plain status lines even on a terminal"
    )


def scan_config(frequency: float | None, step: float) -> tuple[float, float]:
    """``(frequency Hz, resolution deg)`` of the fake sensor for an output ``step`` (deg): the
    LMS1xx measures 0.25 deg only at 25 Hz."""
    if step < 0.5:
        if frequency == 50.0:
            raise ConfigError(
                "--step 0.25 needs 0.25 deg scans, which the LMS100 makes only at 25 Hz: "
                "use --frequency 25"
            )
        return 25.0, 0.25
    return (50.0 if frequency is None else float(frequency)), 0.5


def free_port() -> int:
    """A TCP port on 127.0.0.1 that was free a moment ago."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def open_listening_session(attempts: int = 5) -> tuple[Any, str]:
    """The daemon's zenoh session listening on a free loopback port, and that endpoint. zenoh
    does not report the port it bound for ``:0``, so a free port is picked and, should another
    process take it first, the next one is tried."""
    last: ConfigError | None = None
    for _ in range(attempts):
        endpoint = f"tcp/127.0.0.1:{free_port()}"
        try:
            return open_session(ZenohSettings(listen=(endpoint,)), "serve"), endpoint
        except ConfigError as exc:
            last = exc
    assert last is not None
    raise last


class LogTap(logging.Handler):
    """Keeps log records while the terminal view owns the screen; they are printed afterwards."""

    def __init__(self) -> None:
        super().__init__(logging.WARNING)
        self.records: deque[logging.LogRecord] = deque(maxlen=200)

    def emit(self, record: logging.LogRecord) -> None:
        self.records.append(record)

    def summary(self, limit: int = 20) -> list[tuple[str, int]]:
        """The distinct messages kept (oldest first) and how often each came; at most ``limit``."""
        counts = Counter(f"{r.levelname.lower()}: {r.getMessage()}" for r in self.records)
        return list(counts.items())[-limit:]

    def recent(self, seconds: float = 5.0) -> str:
        """The last message if it came within ``seconds``, else ``""``."""
        r = self.records[-1] if self.records else None
        if r is None or time.time() - r.created > seconds:
            return ""
        return f"{r.levelname.lower()}: {r.getMessage()}"


@contextlib.contextmanager
def quiet_logs(level: int, tap: LogTap | None) -> Iterator[None]:
    """Root logging at ``level`` (the fake sensor logs every command at INFO); with ``tap``, the
    records go to it instead of the terminal."""
    root = logging.getLogger()
    old_level, old_handlers = root.level, list(root.handlers)
    root.setLevel(level)
    if tap is not None:
        root.handlers = [tap]
    try:
        yield
    finally:
        root.handlers = old_handlers
        root.setLevel(old_level)


class Demo:
    """The fake sensor, the service pipeline and the view; :meth:`close` ends all of them."""

    def __init__(self, settings: config_mod.SensorSettings, *, scene: str, seed: int = 0) -> None:
        """``settings``: the pipeline's (its ``url`` is filled in with the fake sensor's, which
        scans at its ``frequency_hz`` and ``resolution_deg``)."""
        from fakesensor.server import FakeSensor
        from fakesensor.sources import SceneSource
        from service.cli.serve import build_pipeline, make_segment
        from service.view import LiveView

        make_segment(settings.method)  # an unknown method is a usage error before anything starts
        self.scene = scene
        self.settings = settings
        self.sensor: Any = None
        self.daemon: Any = None
        self.viewer: Any = None
        self.pipeline: Any = None
        self.view: Any = None
        try:
            source = SceneSource(scene, walk=True, seed=seed)
            self.sensor = FakeSensor(
                ports=(0,),
                source=source,
                frequency=settings.frequency_hz,
                resolution=settings.resolution_deg,
                seed=seed,
                warmup=0.2,
                spinup=0.2,
            )
            self.sensor.start()
            self.sensor_url = f"tcp://127.0.0.1:{self.sensor.ports[0]}"
            self.settings = settings = dataclasses.replace(settings, url=self.sensor_url)
            self.daemon, self.endpoint = open_listening_session()
            self.pipeline = build_pipeline(self.daemon, settings, allow_config_writes=False)
            self.viewer = open_session(ZenohSettings(connect=(self.endpoint,)), "echo")
            self.view = LiveView(self.viewer, settings.prefix)
            self.pipeline.start()
        except BaseException:
            self.close()
            raise

    @property
    def beams(self) -> int:
        return round(270.0 / self.settings.step_deg) + 1

    def title(self, width: int = 1000) -> str:
        """The title row; parts are left out, least important first, to fit ``width``."""
        parts = [
            "scanseg demo",
            f"fake LMS100, scene {self.scene}, {self.settings.frequency_hz:g} Hz, "
            f"{self.beams} beams",
            self.settings.method,
            f"zenoh {self.endpoint}",
            "Ctrl-C or q quits",
        ]
        for drop in ((), (2,), (2, 3), (1, 2, 3)):
            text = " | ".join(p for i, p in enumerate(parts) if i not in drop)
            if len(text) <= width:
                return text
        return "scanseg demo | q quits"

    def note(self, tap: LogTap | None) -> str:
        """The last row of the view: the daemon's state, then the last warning if any."""
        st = self.view.status
        if st is None:
            parts = ["daemon: starting"]
        else:
            parts = [
                f"daemon: {st.state}, in {st.scans_in_hz:.0f}/s | demo process: "
                f"cpu {100 * st.cpu:.0f}%, rss {st.rss_bytes / 2**20:.0f} MB"
            ]
            if st.error:
                parts.append(st.error)
        recent = tap.recent() if tap is not None else ""
        if recent:
            parts.append(recent)
        elif self.view.scan is None:
            parts.append("waiting for the first scan")
        else:
            parts.append(f"also try: scanseg echo --connect {self.endpoint}")
        return " | ".join(parts)

    def close(self) -> None:
        """Viewer first (nothing left to draw), then the pipeline, its session and the sensor."""
        if self.view is not None:
            self.view.close()
        if self.viewer is not None:
            self.viewer.close()
            self.viewer = None
        if self.pipeline is not None:
            self.pipeline.stop(1.5)
        if self.daemon is not None:
            self.daemon.close()
            self.daemon = None
        if self.sensor is not None:
            self.sensor.close()
            self.sensor = None


def _loop_plain(
    demo: Demo, out: TextIO, stop: threading.Event, t0: float, deadline: float | None
) -> None:
    ticks = 1
    while not stop.is_set():
        due = t0 + ticks * PLAIN_PERIOD_S
        if deadline is not None and due > deadline + 1e-3:
            stop.wait(max(0.0, deadline - time.monotonic()))
            break
        if stop.wait(max(0.0, due - time.monotonic())):
            break
        demo.view.poll()
        print(demo.view.stats.snapshot().plain(), file=out, flush=True)
        ticks += 1
        if demo.pipeline.failed:
            break


def _loop_tty(
    demo: Demo, out: TextIO, stop: threading.Event, deadline: float | None, tap: LogTap
) -> None:
    from service.view import TerminalScreen, use_color

    color = use_color(out)
    with TerminalScreen(out, sys.stdin) as screen:
        next_frame = time.monotonic()
        while not stop.is_set():
            demo.view.poll()
            cols, rows = screen.size()
            title = demo.title(cols - 1)
            screen.draw(demo.view.frame(cols, rows, title=title, note=demo.note(tap), color=color))
            if any(c in "qQ" for c in screen.key_pressed()) or demo.pipeline.failed:
                break
            next_frame += FRAME_PERIOD_S
            now = time.monotonic()
            if deadline is not None and now >= deadline:
                break
            wait = max(0.0, next_frame - now)
            if deadline is not None:
                wait = min(wait, deadline - now)
            if stop.wait(wait):
                break
            if next_frame < time.monotonic() - 1.0:
                next_frame = time.monotonic()


def run(args: argparse.Namespace) -> int:
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        raise ConfigError("--duration must be a positive number of seconds")
    frequency, resolution = scan_config(args.frequency, args.step)
    debug = bool(getattr(args, "debug", False))
    out = sys.stdout
    # a terminal that can move the cursor gets the live view; anything else plain lines
    tty = out.isatty() and not args.plain and os.environ.get("TERM", "") != "dumb"
    tap = LogTap() if tty else None

    stop = threading.Event()

    def on_signal(signum: int, _frame: object) -> None:
        stop.set()

    previous = {sig: signal.signal(sig, on_signal) for sig in (signal.SIGINT, signal.SIGTERM)}
    switch = sys.getswitchinterval()
    sys.setswitchinterval(0.001)  # sensor, daemon and view share one interpreter: hand over often
    try:
        with quiet_logs(logging.DEBUG if debug else logging.WARNING, tap):
            settings = config_mod.SensorSettings(
                name="lms100",
                frequency_hz=frequency,
                resolution_deg=resolution,
                step_deg=args.step,
                method=args.method,
            )
            demo = Demo(settings, scene=args.scene, seed=args.seed)
            try:
                t0 = time.monotonic()
                deadline = None if args.duration is None else t0 + args.duration
                if tty:
                    assert tap is not None
                    _loop_tty(demo, out, stop, deadline, tap)
                else:
                    print(
                        f"scanseg demo: fake LMS100 {demo.sensor_url} (scene {args.scene}, "
                        f"{frequency:g} Hz, {demo.beams} beams) -> serve pipeline ({args.method}) "
                        f"-> zenoh {demo.endpoint} -> view",
                        file=out,
                        flush=True,
                    )
                    _loop_plain(demo, out, stop, t0, deadline)
                demo.view.poll()
                snap = demo.view.stats.snapshot()
                failed, error = demo.pipeline.failed, demo.pipeline.error
            finally:
                demo.close()
    finally:
        sys.setswitchinterval(switch)
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        if tap is not None:
            for text, count in tap.summary():
                print(text + (f" ({count} times)" if count > 1 else ""), file=sys.stderr)
    if tty:
        print(f"scanseg demo: {snap.plain()}", file=out, flush=True)
    if failed:
        raise ScansegError(f"the demo pipeline failed: {error}")
    return 0
