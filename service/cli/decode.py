"""``scanseg decode FILE [--format text|jsonl]``: every telegram of a capture, decoded.

FILE is anything :func:`driver.captures.read_capture` reads: a raw CoLa byte stream, pcap/pcapng,
a sick_scan_xd pcapng.json, or a scanseg recording (the format is detected by content).

``--format jsonl`` writes one JSON object per telegram in stream order (interfaces.md):
``command``, ``dialect``, and for scans ``version``, ``device_number``, ``serial_number``,
``device_status``, ``telegram_counter``, ``scan_counter``, ``time_since_startup_us``,
``time_of_transmission_us``, ``scan_frequency_hz``, ``measurement_frequency`` and ``channels``
(``name``, ``scale``, ``offset``, ``start_angle_deg``, ``step_deg``, ``values`` as sent), plus the
optional blocks. Other telegrams carry ``args`` (decoded by name) where the layout is known and
``raw`` (hex) where it is not. A stretch that cannot be decoded is ``{"error": ..., "offset": N}``
and decoding goes on. The default text format prints one line per telegram.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from typing import IO, Any

from service.config import add_format_argument

NAME = "decode"
HELP = "decode a capture (raw CoLa stream, pcap/pcapng, sick_scan_xd pcapng.json, recording)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("file", help="capture file (raw CoLa, pcap/pcapng, pcapng.json, recording)")
    add_format_argument(
        parser, help="text (one line per telegram, default) or jsonl (one JSON object per telegram)"
    )
    parser.add_argument(
        "--port",
        type=int,
        action="append",
        help="sensor TCP port in pcap/pcapng files (repeatable; default 2111 and 2112)",
    )
    parser.add_argument(
        "--keep-duplicates",
        action="store_true",
        help="keep retransmitted duplicate telegrams of pcapng.json captures",
    )


def _num(x: float) -> float | str:
    """JSON-safe float: NaN and infinities as strings."""
    return x if math.isfinite(x) else str(x)


def _jsonable(v: Any) -> Any:
    from driver.cola import DeviceTime, RawArgs

    if isinstance(v, float):
        return _num(v)
    if isinstance(v, DeviceTime):
        return v.isoformat()
    if isinstance(v, RawArgs):
        return v.data.hex()
    if isinstance(v, bytes):
        return v.hex()
    if isinstance(v, dict):
        return {k: _jsonable(x) for k, x in v.items()}
    if isinstance(v, tuple | list):
        return [_jsonable(x) for x in v]
    return v


def _scan_data(tel: Any) -> Any:
    """The :class:`~driver.cola.ScanData` a telegram carries, or None for any other telegram."""
    from driver.cola import ScanData

    args = tel.args
    return args[0] if len(args) == 1 and isinstance(args[0], ScanData) else None


def scan_row(s: Any) -> dict[str, Any]:
    """The JSON fields of one :class:`~driver.cola.ScanData` (the ``decode --format jsonl``
    format: written out field by field, so that it changes only here)."""
    chans = [
        {
            "name": c.name,
            "scale": _num(c.scale),
            "offset": _num(c.offset),
            "start_angle_deg": c.start_angle / 10000.0,
            "step_deg": c.step / 10000.0,
            "bits": c.bits,
            "values": c.values.tolist(),
        }
        for c in (*s.channels16, *s.channels8)
    ]
    t = s.timestamp
    return {
        "version": s.version,
        "device_number": s.device_number,
        "serial_number": s.serial_number,
        "device_status": list(s.device_status),
        "telegram_counter": s.telegram_counter,
        "scan_counter": s.scan_counter,
        "time_since_startup_us": s.time_since_startup_us,
        "time_of_transmission_us": s.time_of_transmission_us,
        "inputs": list(s.inputs),
        "outputs": list(s.outputs),
        "reserved": s.reserved,
        "scan_frequency_hz": s.scan_frequency / 100.0,
        "measurement_frequency": s.measurement_frequency,
        "encoders": [list(e) for e in s.encoders],
        "channels": chans,
        "position": _jsonable(s.position),
        "device_name": s.device_name,
        "comment": s.comment,
        "timestamp": None if t is None else t.isoformat(),
        "event": _jsonable(s.event),
    }


def telegram_row(item: Any) -> dict[str, Any]:
    """One JSON object for a :class:`~driver.captures.CapturedTelegram`."""
    from driver.cola import describe_args

    tel = item.telegram
    if item.is_issue:
        return {
            "error": str(tel.error),
            "offset": tel.offset,
            "length": tel.length,
            "direction": item.direction,
            "time": item.time,
            "raw": tel.raw[:256].hex(),
        }
    row: dict[str, Any] = {
        "command": tel.command,
        "dialect": tel.dialect.value if tel.dialect else None,
        "direction": item.direction,
        "time": item.time,
        "offset": item.offset,
    }
    if tel.kind == "sFA":
        row["error_code"] = tel.error_code
        row["error_name"] = tel.error_name
        return row
    scan = _scan_data(tel)
    if scan is not None:
        row.update(scan_row(scan))
        return row
    raw = tel.raw
    if raw is not None:
        row["raw"] = raw.data.hex()
        if raw.dialect.value == "A":
            row["text"] = raw.data.decode("latin-1")
        return row
    named = describe_args(tel)
    row["args"] = _jsonable(named) if named is not None else _jsonable(list(tel.args))
    return row


def _text_args(tel: Any) -> str:
    from driver.cola import describe_args

    raw = tel.raw
    if raw is not None:
        if raw.dialect.value == "A":
            text = raw.data.decode("latin-1")
            return "raw " + (text if len(text) <= 80 else text[:77] + "...")
        h = raw.data.hex()
        return f"raw[{len(raw.data)}] " + (h if len(h) <= 80 else h[:77] + "...")
    named = describe_args(tel)
    if named is None:
        return " ".join(map(str, tel.args))
    parts = []
    for k, v in _jsonable(named).items():
        s = json.dumps(v, separators=(",", ":")) if isinstance(v, list | dict) else str(v)
        if len(s) > 60:
            s = s[:57] + "..."
        parts.append(f"{k}={s}")
    return " ".join(parts)


def text_line(item: Any) -> str:
    """One human-readable line for a captured telegram."""
    tel = item.telegram
    when = "-" if item.time is None else f"{item.time:.6f}"
    if item.is_issue:
        return f"{when} {item.direction:6} ! offset {tel.offset} (+{tel.length}): {tel.error}"
    head = f"{when} {item.direction:6} {tel.dialect.value if tel.dialect else '?'} {tel.command}"
    if tel.kind == "sFA":
        return f"{head} {tel.error_code} ({tel.error_name})"
    s = _scan_data(tel)
    if s is not None:
        chans = " ".join(
            f"{c.name}[{len(c.values)}]x{c.bits}b {c.start_angle / 1e4:g}+{c.step / 1e4:g}deg"
            for c in (*s.channels16, *s.channels8)
        )
        extra = f" {s.timestamp.isoformat()}" if s.timestamp is not None else ""
        return (
            f"{head} tel {s.telegram_counter} scan {s.scan_counter} "
            f"t {s.time_since_startup_us}us {s.scan_frequency / 100:g}Hz "
            f"status {s.device_status[0]:02X}{s.device_status[1]:02X} {chans}{extra}"
        )
    args = _text_args(tel)
    return f"{head} {args}" if args else head


def decode(path: str, out: IO[str], fmt: str, **kwargs: Any) -> tuple[int, int, int]:
    """Write every telegram of ``path`` to ``out``; returns (telegrams, scans, issues)."""
    from driver.captures import read_capture

    n = scans = issues = 0
    for item in read_capture(path, **kwargs):
        if item.is_issue:
            issues += 1
        else:
            n += 1
            scans += _scan_data(item.telegram) is not None
        if fmt == "jsonl":
            out.write(json.dumps(telegram_row(item), separators=(",", ":")) + "\n")
        else:
            out.write(text_line(item) + "\n")
    return n, scans, issues


def run(args: argparse.Namespace) -> int:
    from driver.captures import CaptureStats

    stats = CaptureStats()
    dedupe = not args.keep_duplicates
    n, scans, issues = decode(
        args.file, sys.stdout, args.format, dedupe=dedupe, ports=args.port, stats=stats
    )
    sys.stdout.flush()
    dup = f", {stats.duplicates} duplicates dropped" if stats.duplicates else ""
    print(
        f"{args.file}: {stats.format}, {n} telegrams ({scans} scans), {issues} issues{dup}",
        file=sys.stderr,
    )
    return 0
