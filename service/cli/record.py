"""``scanseg record --sensor URL --out FILE [--mcap FILE] [--count N | --duration S]``.

Records a sensor session.

The driver runs the normal start-up (login, configuration, streaming) and every chunk of bytes
read from and written to the sensor goes into a scanseg recording (:mod:`driver.recording`) with
its host time, so ``scanseg decode``, ``scanseg segment`` and the fake sensor's ``--replay`` read
it back. Reconnects are recorded too. ``--mcap FILE`` also (or instead) writes an MCAP file of the
scans and their lines (segmented with ``--method``, default hybrid) that the Foxglove app opens;
it needs the ``[foxglove]`` extra. A progress line on stderr says how far it got. Ctrl-C ends
the recording cleanly (the file is complete up to that point; exit status 0).
"""

from __future__ import annotations

import argparse
import contextlib
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, TextIO

from driver.errors import ConfigError, TransportError

if TYPE_CHECKING:
    from driver.lms100 import DriverConfig
    from driver.scan import Scan

NAME = "record"
HELP = "record the sensor's telegrams with receive timestamps"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--sensor", required=True, help="tcp://HOST[:PORT] or serial://DEVICE...")
    parser.add_argument("--out", help="recording file to write")
    parser.add_argument("--mcap", help="also write scans and lines to this MCAP file (Foxglove)")
    parser.add_argument("--method", default="hybrid", help="segmentation method for --mcap")
    stop = parser.add_mutually_exclusive_group()
    stop.add_argument("--count", type=int, help="stop after N scans")
    stop.add_argument("--duration", type=float, help="stop after S seconds")
    parser.add_argument("--dialect", choices=("auto", "a", "b"), default="auto")
    parser.add_argument("--password", default="client", help="SetAccessMode level-3 password")
    parser.add_argument("--frequency", type=float, choices=(25.0, 50.0))
    parser.add_argument("--resolution", type=float, choices=(0.25, 0.5))
    parser.add_argument("--rssi", action="store_true", help="ask for remission values too")
    parser.add_argument("--mode", choices=("stream", "poll"), default="stream")
    parser.add_argument("--force", action="store_true", help="overwrite an existing file")


class _Progress:
    """One progress line on stderr: rewritten in place on a terminal, every 5 s otherwise."""

    def __init__(self, stream: TextIO, what: str) -> None:
        self.stream = stream
        self.tty = stream.isatty()
        self.what = what
        self.every = 0.25 if self.tty else 5.0
        self.next = 0.0
        self.t0 = time.monotonic()

    def show(self, scans: int, nbytes: int, *, final: bool = False) -> None:
        now = time.monotonic()
        if not final and now < self.next:
            return
        self.next = now + self.every
        line = (
            f"recording {self.what}: {scans} scans, {nbytes / 1024:.0f} KiB, {now - self.t0:.1f} s"
        )
        if self.tty:
            self.stream.write("\r" + line + ("\n" if final else ""))
        else:
            self.stream.write(line + "\n")
        self.stream.flush()


def run(args: argparse.Namespace) -> int:
    if args.count is not None and args.count < 1:
        raise ConfigError("--count must be at least 1")
    if args.duration is not None and not args.duration > 0:
        raise ConfigError("--duration must be positive")
    if args.out is None and args.mcap is None:
        raise ConfigError("give --out FILE (recording), --mcap FILE, or both")
    for name in (args.out, args.mcap):
        if name is not None and Path(name).exists() and not args.force:
            raise ConfigError(f"{name} exists (use --force to overwrite)")
    with contextlib.ExitStack() as stack:
        on_scan = None
        if args.mcap is not None:
            from segmenter import make_segmenter
            from service.foxglove import McapRecorder

            segment = make_segmenter(args.method)
            mcap = stack.enter_context(McapRecorder(args.mcap, overwrite=args.force))

            def on_scan(scan: Scan, seq: int) -> None:
                mcap.publish(scan, segment(scan.ranges, scan.angles), seq)

        from driver.lms100 import DriverConfig

        cfg = DriverConfig(
            url=args.sensor,
            dialect=args.dialect,
            password=args.password,
            frequency_hz=args.frequency,
            resolution_deg=args.resolution,
            rssi=args.rssi,
            mode=args.mode,
        )
        return _record(args, cfg, on_scan)


def _record(
    args: argparse.Namespace, cfg: DriverConfig, on_scan: Callable[[Scan, int], None] | None
) -> int:
    from driver.lms100 import Lms100
    from driver.recording import RecordingWriter

    out = Path(args.out) if args.out is not None else None
    meta = {"sensor": args.sensor, "dialect": args.dialect, "recorder": "scanseg record"}
    scans = 0
    with RecordingWriter(out, meta) if out is not None else contextlib.nullcontext() as writer:

        def on_bytes(direction: str, data: bytes, t: float) -> None:
            if writer is None:
                return
            if direction == "tx":
                data = _redact_login(data)
            writer.write("device" if direction == "rx" else "client", data, round(t * 1e9))

        progress = _Progress(sys.stderr, args.sensor)
        sensor = Lms100.open(cfg, on_bytes=on_bytes)
        try:
            if sensor.identity is None:  # the first attempt failed: say why instead of waiting
                raise TransportError(f"{args.sensor}: {sensor.stats.last_error}")
            deadline = None if args.duration is None else time.monotonic() + args.duration
            try:
                for scan in sensor.scans():
                    scans += 1
                    if on_scan is not None:
                        on_scan(scan, scans)
                    progress.show(scans, writer.bytes if writer is not None else 0)
                    if args.count is not None and scans >= args.count:
                        break
                    if deadline is not None and time.monotonic() >= deadline:
                        break
            except KeyboardInterrupt:
                pass
        finally:
            sensor.close()  # the clean stop's bytes are recorded too
            progress.show(scans, writer.bytes if writer is not None else 0, final=True)
    st = sensor.stats
    what = [str(p) for p in (out, args.mcap) if p is not None]
    size = f"{writer.records} records, {writer.bytes} bytes " if writer is not None else ""
    print(
        f"{' + '.join(what)}: {scans} scans, {size}"
        f"(reconnects {st.reconnects}, lost {st.lost_scans}, corrupt {st.corrupt_telegrams})",
        file=sys.stderr,
    )
    return 0


def _redact_login(data: bytes) -> bytes:
    """Our ``SetAccessMode`` request with the password hash zeroed (it works as a credential).

    The driver writes each request with one write, so a chunk holding SetAccessMode is exactly
    that one telegram; it is re-encoded in its own dialect with hash 0.
    """
    if b"SetAccessMode" not in data:
        return data
    from driver.cola import Dialect, encode_telegram, request_method

    dialect = Dialect.B if data.startswith(b"\x02\x02\x02\x02") else Dialect.A
    return encode_telegram(request_method("SetAccessMode", 3, 0), dialect)
