"""``scanseg echo``: subscribe and print scans, lines, status and liveliness, one compact line each,
with rates and latency (now - stamp) every ``--interval`` seconds.

Output lines (text)::

    scan   scanseg/lms100 seq=12 beams=271 valid=250 min=0.31m max=19.20m age=0.4ms
    lines  scanseg/lms100 seq=12 scan_seq=12 n=14 longest=4.52m age=0.9ms
    status scanseg/lms100 state=streaming in=50.0/s out=50.0/s drops=0 p50=0.6ms p99=1.2ms ...
    alive  scanseg/lms100 up | down
    # rates scanseg/lms100/lines 50.0/s age p50=0.8ms p99=1.9ms missed=2 | ...

``missed`` (shown once it is not 0) counts the messages of a key that never arrived since echo
started: gaps in ``seq``, which every publisher numbers without holes. A ``seq`` that goes back (the
daemon restarted) starts the count afresh from there.

``--format jsonl`` prints one JSON object per message instead (arrays summarised). Exits after
``--count N`` messages or ``--duration S`` seconds, or on Ctrl-C.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import threading
import time
from collections import deque
from typing import Any, TextIO

import numpy as np
import zenoh

from scanseg.errors import ConfigError
from service import schema
from service.config import add_duration_argument, add_format_argument
from service.pipeline import percentiles_ms
from service.zenoh_config import add_zenoh_arguments, open_session, settings_from_args

NAME = "echo"
HELP = "subscribe and print scans / lines / status, with rates and latency"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--key", default="scanseg/**", help="key expression (default scanseg/**)")
    add_zenoh_arguments(parser, "echo")
    parser.add_argument("--count", type=int, metavar="N", help="exit after N messages")
    add_duration_argument(parser, default=None, help="exit after S seconds")
    parser.add_argument(
        "--interval", type=float, default=1.0, metavar="S", help="rates every S s (0: never)"
    )
    add_format_argument(parser)
    parser.add_argument("--quiet", action="store_true", help="print only the rates")


def _ms(x: float) -> str:
    return "-" if math.isnan(x) else f"{x:.1f}ms"


def _prefix(key: str) -> str:
    return key.rsplit("/", 1)[0]


def describe(key: str, msg: schema.Message, age_s: float) -> str:
    """The one-line text form of a message received ``age_s`` after its stamp."""
    age = f"age={age_s * 1e3:.1f}ms"
    p = _prefix(key)
    if isinstance(msg, schema.ScanMsg):
        r = msg.ranges
        valid = r[np.isfinite(r)]
        lo = f"{valid.min():.2f}m" if valid.size else "-"
        hi = f"{valid.max():.2f}m" if valid.size else "-"
        return f"scan   {p} seq={msg.seq} beams={r.size} valid={valid.size} min={lo} max={hi} {age}"
    if isinstance(msg, schema.LinesMsg):
        longest = max((x.length for x in msg.lines), default=0.0)
        return (
            f"lines  {p} seq={msg.seq} scan_seq={msg.scan_seq} n={len(msg.lines)} "
            f"longest={longest:.2f}m {age}"
        )
    lat = msg.latency_ms
    drops = sum(int(v) for v in msg.drops.values())
    return (
        f"status {p} state={msg.state} in={msg.scans_in_hz:.1f}/s out={msg.lines_out_hz:.1f}/s "
        f"drops={drops} reconnects={msg.reconnects} p50={_ms(lat.get('p50', math.nan))} "
        f"p99={_ms(lat.get('p99', math.nan))} "
        f"segment_p50={_ms(msg.segment_ms.get('p50', math.nan))} cpu={msg.cpu * 100:.1f}% "
        f"rss={msg.rss_bytes / 2**20:.0f}MB"
        + (f" device={msg.device_health}" if msg.device_health not in (None, "ok") else "")
        + (f" error={msg.error!r}" if msg.error else "")
    )


def as_json(key: str, msg: schema.Message, age_s: float) -> dict[str, Any]:
    """The JSON form: the message's fields, arrays summarised, plus ``key`` and ``age_ms``."""
    d = msg.to_dict()
    if isinstance(msg, schema.ScanMsg):
        r = msg.ranges
        d["ranges"] = {"n": int(r.size), "valid": int(np.isfinite(r).sum())}
        if msg.intensities is not None:
            d["intensities"] = {"n": int(msg.intensities.size)}
    d["key"] = key
    d["age_ms"] = age_s * 1e3
    return schema.json_safe(d)


class Echo:
    """Hands samples from zenoh's threads to the printing thread (callbacks only copy)."""

    def __init__(self, out: TextIO, fmt: str = "text", quiet: bool = False) -> None:
        self.out, self.fmt, self.quiet = out, fmt, quiet
        self.inbox: deque[tuple[str, bytes, float] | tuple[str, str, float]] = deque(maxlen=4096)
        self.ready = threading.Event()
        self.count = 0
        self._window: dict[str, list[float]] = {}
        self._alive: dict[str, bool] = {}
        self._gaps: dict[str, schema.SeqGaps] = {}

    def on_sample(self, sample: zenoh.Sample) -> None:
        self.inbox.append((str(sample.key_expr), sample.payload.to_bytes(), time.time()))
        self.ready.set()

    def on_alive(self, sample: zenoh.Sample) -> None:
        kind = "up" if sample.kind == zenoh.SampleKind.PUT else "down"
        self.inbox.append(("@alive", f"{sample.key_expr} {kind}", time.time()))
        self.ready.set()

    def drain(self, limit: int | None = None) -> int:
        """Print what arrived; returns how many messages were printed."""
        printed = 0
        while self.inbox and (limit is None or printed < limit):
            key, payload, t = self.inbox.popleft()
            if key == "@alive":
                assert isinstance(payload, str)
                k, state = payload.rsplit(" ", 1)
                if self._alive.get(k) == (state == "up"):
                    continue  # history and live declaration may both report one token
                self._alive[k] = state == "up"
                line = (
                    f"alive  {_prefix(k)} {state}"
                    if self.fmt == "text"
                    else json.dumps({"key": k, "alive": state == "up"})
                )
            else:
                assert isinstance(payload, bytes)
                try:
                    msg = schema.unpack(key, payload)
                except schema.SchemaError as exc:
                    line = f"error  {key}: {exc}"
                else:
                    age = t - msg.stamp
                    self._gaps.setdefault(key, schema.SeqGaps()).update(msg.seq)
                    self._window.setdefault(key, []).append(age)
                    if self.fmt == "text":
                        line = describe(key, msg, age)
                    else:
                        line = json.dumps(as_json(key, msg, age), allow_nan=False, default=str)
            if not self.quiet:
                print(line, file=self.out)
            printed += 1
        if printed:
            self.out.flush()
        self.count += printed
        return printed

    @property
    def missed(self) -> dict[str, int]:
        """key -> messages that never arrived (gaps in ``seq``), for the keys with any."""
        return {k: g.missed for k, g in self._gaps.items() if g.missed}

    def rates(self, dt: float) -> str | None:
        """``# rates`` line over the last ``dt`` s (and reset the window)."""
        if not self._window or dt <= 0:
            return None
        parts = []
        for key in sorted(self._window):
            ages = self._window[key]
            p = percentiles_ms(ages)
            missed = self._gaps[key].missed  # every key of the window has its gaps
            parts.append(
                f"{key} {len(ages) / dt:.1f}/s age p50={_ms(p['p50'])} p99={_ms(p['p99'])}"
                + (f" missed={missed}" if missed else "")
            )
        self._window.clear()
        return "# rates " + " | ".join(parts)


def run(args: argparse.Namespace) -> int:
    if args.count is not None and args.count < 1:
        raise ConfigError("--count must be >= 1")
    if args.duration is not None and args.duration <= 0:
        raise ConfigError("--duration must be > 0")
    settings = settings_from_args(args)
    echo = Echo(sys.stdout, args.format, args.quiet)
    deadline = None if args.duration is None else time.monotonic() + args.duration
    with open_session(settings, "echo") as session:
        session.declare_subscriber(args.key, zenoh.handlers.Callback(echo.on_sample))
        session.liveliness().declare_subscriber(
            args.key, zenoh.handlers.Callback(echo.on_alive), history=True
        )
        last = time.monotonic()
        while True:
            now = time.monotonic()
            if deadline is not None and now >= deadline:
                break
            timeout = 0.2 if deadline is None else max(0.0, min(0.2, deadline - now))
            echo.ready.wait(timeout)
            echo.ready.clear()
            left = None if args.count is None else args.count - echo.count
            echo.drain(left)
            if args.count is not None and echo.count >= args.count:
                break
            now = time.monotonic()
            if args.interval and now - last >= args.interval:
                line = echo.rates(now - last)
                if line and args.format == "text":
                    print(line, flush=True)
                last = now
    return 0
