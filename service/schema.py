"""The zenoh message schema of scanseg (version 1): the one module subscribers import.

Every payload is a msgpack map with ``"v"`` (schema version, 1), ``"sensor"`` (the sensor name),
``"seq"`` (per-sensor counter of the stream) and ``"stamp"`` (host time, float seconds since the
Unix epoch, at which the scan's telegram was received; latency is measured from it).

Keys (``<prefix>`` defaults to ``scanseg/<name>``):

==================  ==============  ==========================================================
key                 message         encoding
==================  ==============  ==========================================================
``<prefix>/scan``   :class:`ScanMsg`     ``application/msgpack;scanseg.scan.v1``
``<prefix>/lines``  :class:`LinesMsg`    ``application/msgpack;scanseg.lines.v1``
``<prefix>/status`` :class:`StatusMsg`   ``application/msgpack;scanseg.status.v1``
==================  ==============  ==========================================================

Arrays travel as little-endian float32 bytes (msgpack ``bin``): ``ranges`` in metres with NaN
where there was no echo. Unknown extra fields are ignored on unpack (the schema may grow); a missing
field, a wrong type or another version raises :class:`SchemaError`.

Use::

    from service import schema
    msg = schema.unpack(sample.key_expr, sample.payload.to_bytes())   # ScanMsg | LinesMsg | ...
    ranges = msg.ranges                                                # (N,) float32, m
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, ClassVar, Self

import msgpack
import numpy as np

from driver.scan import Scan, beam_angles
from scanseg.errors import ConfigError, ScansegError

if TYPE_CHECKING:
    from segmenter.line import Line

#: The schema version this module writes and reads.
SCHEMA_VERSION = 1
#: The zenoh encoding (MIME type) of every payload; the schema name follows after ``;``.
MIME = "application/msgpack"
SCAN_SCHEMA = "scanseg.scan.v1"
LINES_SCHEMA = "scanseg.lines.v1"
STATUS_SCHEMA = "scanseg.status.v1"
CONFIG_SCHEMA = "scanseg.config.v1"

_F32 = np.dtype("<f4")


class SchemaError(ScansegError, ValueError):
    """A payload that is not a valid scanseg message of this schema version."""


# --- helpers ----------------------------------------------------------------------------------


def _f32_bytes(a: np.ndarray) -> bytes:
    return np.ascontiguousarray(a, dtype=_F32).tobytes()


def _f32_array(raw: object, name: str) -> np.ndarray:
    if not isinstance(raw, bytes | bytearray | memoryview):
        raise SchemaError(
            f"{name}: expected bytes (little-endian float32), got {type(raw).__name__}"
        )
    if len(raw) % 4:
        raise SchemaError(f"{name}: {len(raw)} bytes is not a whole number of float32 values")
    return np.frombuffer(raw, dtype=_F32)


def _get(m: Mapping[str, Any], name: str, kinds: type | tuple[type, ...]) -> Any:
    try:
        value = m[name]
    except KeyError:
        raise SchemaError(f"missing field {name!r}") from None
    # msgpack gives int for whole floats written by other languages; accept int where float is due
    if kinds is float and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    if isinstance(value, bool) and kinds in (int, float):
        raise SchemaError(f"field {name!r}: expected {kinds.__name__}, got bool")
    if not isinstance(value, kinds):
        want = kinds.__name__ if isinstance(kinds, type) else "/".join(k.__name__ for k in kinds)
        raise SchemaError(f"field {name!r}: expected {want}, got {type(value).__name__}")
    return value


def _optional(m: Mapping[str, Any], name: str, kinds: type | tuple[type, ...], default: Any) -> Any:
    """``m[name]`` checked by :func:`_get`, or ``default`` when the field is missing."""
    return _get(m, name, kinds) if name in m else default


def _typed(m: Mapping[str, Any], **kinds: type | tuple[type, ...]) -> dict[str, Any]:
    """``{name: value}`` of the fields ``name=kind`` of ``m``, each checked by :func:`_get`."""
    return {name: _get(m, name, k) for name, k in kinds.items()}


def _header(m: object, kind: str) -> Mapping[str, Any]:
    if not isinstance(m, Mapping):
        raise SchemaError(f"{kind}: payload is not a msgpack map")
    v = m.get("v")
    if v != SCHEMA_VERSION:
        raise SchemaError(f"{kind}: schema version {v!r}, this reader knows {SCHEMA_VERSION}")
    return m


def _point(raw: object, name: str) -> tuple[float, float]:
    if not isinstance(raw, list | tuple) or len(raw) != 2:
        raise SchemaError(f"{name}: expected [x, y]")
    try:
        x, y = float(raw[0]), float(raw[1])
    except (TypeError, ValueError) as exc:
        raise SchemaError(f"{name}: expected numbers, got {raw!r}") from exc
    return (x, y)


class _Packed:
    """The msgpack round trip the three messages share, over their own ``to_dict`` and
    ``from_dict``; ``KIND`` is the message kind (the key's last chunk)."""

    KIND: ClassVar[str]

    def to_msgpack(self) -> bytes:
        return msgpack.packb(self.to_dict(), use_bin_type=True)  # type: ignore[attr-defined]

    @classmethod
    def from_msgpack(cls, payload: bytes | bytearray | memoryview) -> Self:
        try:
            m = msgpack.unpackb(payload, raw=False, strict_map_key=True)
        except (msgpack.UnpackException, ValueError, TypeError) as exc:
            raise SchemaError(f"{cls.KIND}: not valid msgpack ({exc})") from exc
        return cls.from_dict(m)  # type: ignore[attr-defined]  # checks the header


# --- scan -------------------------------------------------------------------------------------

#: the scalar fields of a scan message after ``v`` and their types (what from_dict checks)
_SCAN_FIELDS: dict[str, type] = {
    "sensor": str,
    "seq": int,
    "stamp": float,
    "scan_time": float,
    "time_increment": float,
    "scan_period": float,
    "device_time_us": int,
    "scan_counter": int,
    "angle_min": float,
    "angle_increment": float,
    "range_max": float,
}


def _scan_map(scan: Scan | ScanMsg, sensor: str, seq: int) -> dict[str, Any]:
    """The map of a scan message (version :data:`SCHEMA_VERSION`) of a driver scan or a scan
    message (their fields have the same names)."""
    # written out: one per scan in the daemon (0.9 us; a loop over _SCAN_FIELDS took 1.5)
    status = scan.device_status
    d: dict[str, Any] = {
        "v": SCHEMA_VERSION,
        "sensor": sensor,
        "seq": int(seq),
        "stamp": float(scan.stamp),
        "scan_time": float(scan.scan_time),
        "time_increment": float(scan.time_increment),
        "scan_period": float(scan.scan_period),
        "device_time_us": int(scan.device_time_us),
        "scan_counter": int(scan.scan_counter),
        "angle_min": float(scan.angle_min),
        "angle_increment": float(scan.angle_increment),
        "range_max": float(scan.range_max),
        "ranges": _f32_bytes(scan.ranges),
        "device_status": [int(status[0]), int(status[1])],
    }
    if scan.intensities is not None:
        d["intensities"] = _f32_bytes(scan.intensities)
    return d


@dataclass(frozen=True, eq=False)
class ScanMsg(_Packed):
    """One scan on ``<prefix>/scan``.

    ``ranges`` ``(N,)`` float32 m (NaN = no echo), beam ``i`` at ``angle_min + i *
    angle_increment`` rad in the sensor frame (x forward, y left, counter-clockwise).
    ``intensities`` ``(N,)`` float32 (raw remission) or ``None``. Times in seconds; ``stamp`` and
    ``scan_time`` are host Unix times; ``device_time_us`` is the device clock (us since power-up).
    ``device_status``: the scan's two device-status bytes as sent, low byte first (bits: 1 error,
    2 contamination warning, 4 contamination error; see :mod:`driver.health`); ``(0, 0)`` when a
    publisher does not send it.
    """

    sensor: str
    seq: int
    stamp: float
    scan_time: float
    time_increment: float
    scan_period: float
    device_time_us: int
    scan_counter: int
    angle_min: float
    angle_increment: float
    range_max: float
    ranges: np.ndarray
    intensities: np.ndarray | None = None
    device_status: tuple[int, int] = (0, 0)
    v: int = SCHEMA_VERSION

    SCHEMA: ClassVar[str] = SCAN_SCHEMA
    KIND: ClassVar[str] = "scan"

    @classmethod
    def from_scan(cls, scan: Scan, sensor: str, seq: int | None = None) -> ScanMsg:
        """The message of a driver :class:`~driver.scan.Scan` (``seq`` defaults to its seq)."""
        return cls(
            sensor=sensor,
            seq=scan.seq if seq is None else seq,
            stamp=scan.stamp,
            scan_time=scan.scan_time,
            time_increment=scan.time_increment,
            scan_period=scan.scan_period,
            device_time_us=scan.device_time_us,
            scan_counter=scan.scan_counter,
            angle_min=scan.angle_min,
            angle_increment=scan.angle_increment,
            range_max=scan.range_max,
            ranges=scan.ranges,
            intensities=scan.intensities,
            device_status=scan.device_status,
        )

    @property
    def angles(self) -> np.ndarray:
        """``(N,)`` float64 beam angles, rad, sensor frame."""
        return beam_angles(self.angle_min, self.angle_increment, len(self.ranges))

    def to_dict(self) -> dict[str, Any]:
        return _scan_map(self, self.sensor, self.seq)

    @staticmethod
    def pack(scan: Scan, sensor: str, seq: int) -> bytes:
        """``ScanMsg.from_scan(scan, sensor, seq).to_msgpack()``, the same bytes, without the
        message object (the daemon's path, once per scan)."""
        return msgpack.packb(_scan_map(scan, sensor, seq), use_bin_type=True)

    @classmethod
    def from_dict(cls, m: Mapping[str, Any]) -> ScanMsg:
        m = _header(m, "scan")
        ranges = _f32_array(_get(m, "ranges", (bytes, bytearray)), "ranges")
        raw_int = m.get("intensities")
        intensities = None if raw_int is None else _f32_array(raw_int, "intensities")
        if intensities is not None and intensities.shape != ranges.shape:
            raise SchemaError(
                f"intensities: {intensities.shape[0]} values for {ranges.shape[0]} ranges"
            )
        status = m.get("device_status", (0, 0))
        ok = isinstance(status, list | tuple) and len(status) == 2
        if not ok or not all(type(b) is int and 0 <= b <= 255 for b in status):
            raise SchemaError(f"field 'device_status': expected two bytes, got {status!r}")
        return cls(
            **_typed(m, **_SCAN_FIELDS),
            ranges=ranges,
            intensities=intensities,
            device_status=(status[0], status[1]),
        )


# --- lines ------------------------------------------------------------------------------------


@dataclass(frozen=True)
class LineMsg:
    """One extracted line: endpoints ``start``/``end`` ``[x, y]`` m (sensor frame), normal form
    ``x cos(alpha) + y sin(alpha) = rho`` (rho m >= 0, alpha rad), ``covariance`` of
    (rho, alpha) as ``[[m^2, m rad], [m rad, rad^2]]``, inlier count, rms orthogonal distance (m),
    and the inlier beam index range ``first_beam..last_beam`` (inclusive) of the scan."""

    start: tuple[float, float]
    end: tuple[float, float]
    rho: float
    alpha: float
    covariance: tuple[tuple[float, float], tuple[float, float]]
    n_inliers: int
    rms: float
    first_beam: int
    last_beam: int

    @classmethod
    def from_line(cls, line: Line) -> LineMsg:
        return cls.from_dict(_line_dict(line))

    @property
    def length(self) -> float:
        """m"""
        return math.hypot(self.end[0] - self.start[0], self.end[1] - self.start[1])

    def to_dict(self) -> dict[str, Any]:
        return _line_dict(self)

    @classmethod
    def from_dict(cls, m: object) -> LineMsg:
        if not isinstance(m, Mapping):
            raise SchemaError("lines: each line must be a map")
        cov = _get(m, "covariance", (list, tuple))
        if len(cov) != 2:
            raise SchemaError("covariance: expected [[a, b], [c, d]]")
        r0, r1 = _point(cov[0], "covariance[0]"), _point(cov[1], "covariance[1]")
        return cls(
            start=_point(_get(m, "start", (list, tuple)), "start"),
            end=_point(_get(m, "end", (list, tuple)), "end"),
            covariance=(r0, r1),
            **_typed(m, rho=float, alpha=float, n_inliers=int, rms=float),
            **_typed(m, first_beam=int, last_beam=int),
        )


def _line_dict(line: Line | LineMsg) -> dict[str, Any]:
    """The map of one line, as :meth:`LineMsg.to_dict` writes it."""
    cov = line.covariance
    if type(cov) is np.ndarray and cov.shape == (2, 2) and cov.dtype == np.float64:
        c = cov.tolist()  # the segmenter's own: no conversion
    else:
        c = np.asarray(cov, dtype=np.float64).reshape(2, 2).tolist()
    start, end = line.start, line.end
    return {
        "start": [float(start[0]), float(start[1])],
        "end": [float(end[0]), float(end[1])],
        "rho": float(line.rho),
        "alpha": float(line.alpha),
        "covariance": c,
        "n_inliers": int(line.n_inliers),
        "rms": float(line.rms),
        "first_beam": int(line.first_beam),
        "last_beam": int(line.last_beam),
    }


def _lines_map(
    sensor: str,
    seq: int,
    stamp: float,
    scan_seq: int,
    scan_time: float,
    scan_counter: int | None,
    lines: Iterable[Line | LineMsg],
) -> dict[str, Any]:
    """The map of a lines message (version :data:`SCHEMA_VERSION`); ``scan_counter`` only when
    known."""
    m: dict[str, Any] = {
        "v": SCHEMA_VERSION,
        "sensor": sensor,
        "seq": int(seq),
        "stamp": float(stamp),
        "scan_seq": int(scan_seq),
        "scan_time": float(scan_time),
    }
    if scan_counter is not None:
        m["scan_counter"] = int(scan_counter)
    m["lines"] = [_line_dict(x) for x in lines]
    return m


@dataclass(frozen=True)
class LinesMsg(_Packed):
    """The lines of one scan on ``<prefix>/lines``; ``scan_seq`` is the ``seq`` of its scan
    message (the daemon sends ``seq == scan_seq``: a gap means scans it had to drop),
    ``stamp``/``scan_time`` are those of the scan (host Unix seconds). ``scan_counter`` is the
    device's 16-bit scan counter, as in the scan message (a step of more than 1 means scans the
    device sent and the daemon never got), so that a subscriber of lines alone sees losses
    upstream too; None from publishers that predate it."""

    sensor: str
    seq: int
    stamp: float
    scan_seq: int
    scan_time: float
    lines: tuple[LineMsg, ...]
    scan_counter: int | None = None
    v: int = SCHEMA_VERSION

    SCHEMA: ClassVar[str] = LINES_SCHEMA
    KIND: ClassVar[str] = "lines"

    @classmethod
    def from_lines(
        cls,
        lines: Iterable[Line],
        scan: Scan,
        sensor: str,
        seq: int | None = None,
        scan_seq: int | None = None,
    ) -> LinesMsg:
        """The message of a segmenter's lines of ``scan``; ``seq`` and ``scan_seq`` default to
        ``scan.seq``."""
        return cls(
            sensor=sensor,
            seq=scan.seq if seq is None else seq,
            stamp=scan.stamp,
            scan_seq=scan.seq if scan_seq is None else scan_seq,
            scan_time=scan.scan_time,
            lines=tuple(LineMsg.from_line(x) for x in lines),
            scan_counter=scan.scan_counter,
        )

    def to_dict(self) -> dict[str, Any]:
        return _lines_map(
            self.sensor,
            self.seq,
            self.stamp,
            self.scan_seq,
            self.scan_time,
            self.scan_counter,
            self.lines,
        )

    @staticmethod
    def pack(lines: Iterable[Line], scan: Scan, sensor: str, seq: int, scan_seq: int) -> bytes:
        """``LinesMsg.from_lines(lines, scan, sensor, seq, scan_seq).to_msgpack()``, the same
        bytes, without the message objects in between (the daemon's path, once per scan)."""
        m = _lines_map(sensor, seq, scan.stamp, scan_seq, scan.scan_time, scan.scan_counter, lines)
        return msgpack.packb(m, use_bin_type=True)

    @classmethod
    def from_dict(cls, m: Mapping[str, Any]) -> LinesMsg:
        m = _header(m, "lines")
        return cls(
            **_typed(m, sensor=str, seq=int, stamp=float, scan_seq=int, scan_time=float),
            lines=tuple(LineMsg.from_dict(x) for x in _get(m, "lines", (list, tuple))),
            scan_counter=_optional(m, "scan_counter", int, None),
        )


# --- status -----------------------------------------------------------------------------------


def _percentiles(p: Mapping[str, Any]) -> dict[str, float]:
    """A ``{"p50", "p99", "max", "n"}`` map as written: ``n`` an int, the rest floats."""
    return {k: int(x) if k == "n" else float(x) for k, x in p.items()}


@dataclass(frozen=True)
class StatusMsg(_Packed):
    """Once a second on ``<prefix>/status``; ``stamp`` is the host time the status was made.

    ``state``: the source's state (driver: ``connecting``, ``configuring``, ``waiting_ready``,
    ``streaming``, ``backoff``, ``stopped``; the pipeline adds ``starting`` and ``failed``).
    ``device``: identity map or ``None`` before the first connection. ``config``: the pipeline's
    settings (as served on ``<prefix>/config``). ``scans_in_hz`` / ``lines_out_hz``: messages
    per second over the last status period. ``drops``: counters of scans not segmented
    (``mailbox``: replaced in the hand-off while the worker was busy; ``publish``: put failures).
    ``reconnects``: the source's reconnect count. ``latency_ms``: telegram ``stamp`` -> lines
    published, ``{"p50", "p99", "max", "n"}`` over the last ``n`` scans. ``cpu``: process CPU time
    / wall time over the last period (1.0 = one core). ``rss_bytes``: resident memory.
    ``source``: the source's stats counters. ``error``: the last error, or ``None``.
    ``segment_ms``: time the worker spent segmenting one scan, the same percentiles as
    ``latency_ms`` (empty from a daemon that does not send it). ``device_health``: what the last
    scan's device-status bytes say, ``ok`` / ``warning`` (contamination warning) / ``error``
    (device error, contamination error) or ``unknown`` before the first scan; ``None`` from a
    source without them (``source`` has the bytes, flags and counters). ``stages_ms``: where the
    time of ``latency_ms`` went, ``{stage: {"p50", "p99", "max", "n"}}`` for the stages
    ``receive``, ``decode``, ``handoff``, ``segment``, ``encode``, ``put`` (see
    :class:`service.pipeline.StageMeter`; empty from a source without codec timing).
    """

    sensor: str
    seq: int
    stamp: float
    state: str
    device: dict[str, Any] | None
    config: dict[str, Any]
    scans_in_hz: float
    lines_out_hz: float
    scans_in: int
    lines_out: int
    drops: dict[str, int]
    reconnects: int
    latency_ms: dict[str, float]
    cpu: float
    rss_bytes: int
    source: dict[str, Any] = field(default_factory=dict)
    error: str | None = None
    segment_ms: dict[str, float] = field(default_factory=dict)
    device_health: str | None = None
    stages_ms: dict[str, dict[str, float]] = field(default_factory=dict)
    v: int = SCHEMA_VERSION

    SCHEMA: ClassVar[str] = STATUS_SCHEMA
    KIND: ClassVar[str] = "status"

    def to_dict(self) -> dict[str, Any]:
        return {
            "v": self.v,
            "sensor": self.sensor,
            "seq": int(self.seq),
            "stamp": float(self.stamp),
            "state": self.state,
            "device": self.device,
            "config": self.config,
            "scans_in_hz": float(self.scans_in_hz),
            "lines_out_hz": float(self.lines_out_hz),
            "scans_in": int(self.scans_in),
            "lines_out": int(self.lines_out),
            "drops": {k: int(n) for k, n in self.drops.items()},
            "reconnects": int(self.reconnects),
            "latency_ms": _percentiles(self.latency_ms),
            "cpu": float(self.cpu),
            "rss_bytes": int(self.rss_bytes),
            "source": self.source,
            "error": self.error,
            "segment_ms": _percentiles(self.segment_ms),
            "device_health": self.device_health,
            "stages_ms": {stage: _percentiles(p) for stage, p in self.stages_ms.items()},
        }

    @classmethod
    def from_dict(cls, m: Mapping[str, Any]) -> StatusMsg:
        m = _header(m, "status")
        device = _optional(m, "device", (Mapping, type(None)), None)
        error = m.get("error")
        segment = _optional(m, "segment_ms", Mapping, {})
        stages = _optional(m, "stages_ms", Mapping, {})
        if not all(isinstance(p, Mapping) for p in stages.values()):
            raise SchemaError("field 'stages_ms': expected a map of maps")
        health = _optional(m, "device_health", (str, type(None)), None)
        maps = _typed(m, config=dict, drops=dict, latency_ms=dict)
        return cls(
            **_typed(m, sensor=str, seq=int, stamp=float, state=str, scans_in_hz=float),
            **_typed(m, lines_out_hz=float, scans_in=int, lines_out=int, reconnects=int),
            **_typed(m, cpu=float, rss_bytes=int),
            **{k: dict(v) for k, v in maps.items()},
            device=None if device is None else dict(device),
            source=dict(m.get("source") or {}),
            error=None if error is None else str(error),
            segment_ms=dict(segment),
            device_health=health,
            stages_ms={str(k): dict(p) for k, p in stages.items()},
        )


Message = ScanMsg | LinesMsg | StatusMsg

#: last key chunk -> message class
KINDS: dict[str, type[ScanMsg] | type[LinesMsg] | type[StatusMsg]] = {
    c.KIND: c for c in (ScanMsg, LinesMsg, StatusMsg)
}


def encoding(kind: str) -> str:
    """The zenoh encoding string of a kind (``"scan"``, ``"lines"``, ``"status"``, ``"config"``)."""
    schema = {**{k: c.SCHEMA for k, c in KINDS.items()}, "config": CONFIG_SCHEMA}.get(kind)
    if schema is None:
        raise SchemaError(f"unknown message kind {kind!r}")
    return f"{MIME};{schema}"


def kind_of(key: object) -> str:
    """The message kind of a key (its last chunk): ``"scan"``, ``"lines"`` or ``"status"``."""
    last = str(key).rsplit("/", 1)[-1]
    if last not in KINDS:
        raise SchemaError(f"{key}: not a scanseg message key (ends in scan, lines or status)")
    return last


def pack(msg: Message) -> bytes:
    """msgpack bytes of a message."""
    return msg.to_msgpack()


def unpack(key: object, payload: bytes | bytearray | memoryview) -> Message:
    """The message on ``key`` (a zenoh ``KeyExpr`` or str): its kind is the key's last chunk."""
    return KINDS[kind_of(key)].from_msgpack(payload)


unpack_scan = ScanMsg.from_msgpack
unpack_lines = LinesMsg.from_msgpack
unpack_status = StatusMsg.from_msgpack


class SeqGaps:
    """The messages of one stream that never arrived, from gaps in ``seq`` (every publisher numbers
    a stream without holes). A ``seq`` that goes back means the publisher restarted: counting goes
    on from there. ``missed`` is the total; :meth:`update` returns the gap before one message."""

    __slots__ = ("last", "missed")

    def __init__(self) -> None:
        self.last: int | None = None
        self.missed = 0

    def update(self, seq: int) -> int:
        last, self.last = self.last, seq
        if last is None or seq <= last + 1:
            return 0
        self.missed += seq - last - 1
        return seq - last - 1


def prefix_for(name: str) -> str:
    """The default key prefix of a sensor name: ``scanseg/<name>``."""
    return f"scanseg/{name}"


def validate_name(name: str) -> str:
    """A sensor name must be one zenoh key chunk: non-empty, no ``/ * $ ? #``, no spaces."""
    if not name or any(c in name for c in "/*$?# \t\n") or name != name.strip():
        raise ConfigError(f"sensor name {name!r}: use letters, digits, '-', '_' or '.'")
    return name


def validate_prefix(prefix: str) -> str:
    """A key prefix: chunks separated by ``/``, no wildcards, no empty chunk."""
    if not prefix or any(not c or any(x in c for x in "*$?# ") for c in prefix.split("/")):
        raise ConfigError(f"key prefix {prefix!r}: use chunks like scanseg/front, no wildcards")
    return prefix


def json_safe(x: Any) -> Any:
    """``x`` with NaN / inf floats (a percentile of nothing) as ``None``, for strict JSON; dicts,
    lists and tuples are walked, tuples become lists."""
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, dict):
        return {k: json_safe(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [json_safe(v) for v in x]
    return x
