"""The daemon's lines messages, written as msgpack by one compiled pass from the kernels' rows.

:meth:`schema.LinesMsg.pack <service.schema.LinesMsg.pack>` builds a Python map per line and
hands it to msgpack; after the 20 or 40 ms a reader sleeps between scans that took 0.2 ms for
15 lines at 1081 beams, and making the :class:`~segmenter.line.Line` objects it packs another
0.15 ms (a study loop paced like the daemon: segment and payload 0.64 ms cold against 0.43 ms
this way). :class:`LinesPacker` writes the same bytes, bit for bit, from a scan's
:class:`~segmenter.line.LineRows` (``numba``, keeping the GIL: :func:`scanseg.jit.short_kernel`),
so the daemon makes no object per line unless an output asks for :class:`~segmenter.line.Line`
objects.

The bytes are those of msgpack-python with ``use_bin_type=True``: maps and arrays with the
smallest header, each float as a float64 (``0xcb``), each int in its smallest encoding, keys
in :func:`~service.schema.LinesMsg.pack`'s order. On a big-endian host (no such one runs
scanseg today) :class:`LinesPacker` falls back to :meth:`schema.LinesMsg.pack`.
"""

from __future__ import annotations

import sys
import time
from dataclasses import fields

import msgpack
import numpy as np

from driver.scan import Scan
from scanseg.jit import kernel, short_kernel
from segmenter.line import LineRows
from service import schema

#: the keys of a line's map: the schema's line fields, in order (start and end are [x, y] arrays)
_LINE_KEYS = tuple(f.name for f in fields(schema.LineMsg))
#: the keys after ``"v"`` and ``"sensor"`` (which the packer's prefix holds), in order
_HEAD_KEYS = ("seq", "stamp", "scan_seq", "scan_time", "scan_counter", "lines")
#: bytes a line takes at the most: its map header, keys, 11 float64s, 3 ints (9 bytes at the
#: most) and 5 array headers (start, end, covariance and its two rows)
_LINE_MAX = 1 + sum(len(msgpack.packb(k)) for k in _LINE_KEYS) + 11 * 9 + 3 * 9 + 5
#: ... and what follows the prefix before the lines: keys, 3 ints, 2 float64s, an array header
_HEAD_MAX = sum(len(msgpack.packb(k)) for k in _HEAD_KEYS) + 3 * 9 + 2 * 9 + 5
_LITTLE_ENDIAN = sys.byteorder == "little"


def _packed_keys(keys: tuple[str, ...]) -> tuple[np.ndarray, np.ndarray]:
    """The msgpack strings of ``keys`` end to end (uint8) and their offsets ``(len + 1,)``."""
    packed = [msgpack.packb(k) for k in keys]
    offsets = np.cumsum([0, *(len(k) for k in packed)]).astype(np.int64)
    return np.frombuffer(b"".join(packed), np.uint8).copy(), offsets


_LINE_KEY_BYTES, _LINE_KEY_AT = _packed_keys(_LINE_KEYS)
_HEAD_KEY_BYTES, _HEAD_KEY_AT = _packed_keys(_HEAD_KEYS)


@kernel
def _f64(dst: np.ndarray, o: int, v: float) -> int:
    """A msgpack float64 at ``dst[o]`` (big-endian, from a little-endian host) -> next offset."""
    one = np.empty(1, np.float64)
    one[0] = v
    raw = one.view(np.uint8)
    dst[o] = 0xCB
    for k in range(8):
        dst[o + 1 + k] = raw[7 - k]
    return o + 9


@kernel
def _tagged(dst: np.ndarray, o: int, tag: int, v: int, n: int) -> int:
    """``tag`` then the low ``n`` bytes of ``v`` big-endian at ``dst[o]`` -> next offset."""
    dst[o] = tag
    for k in range(n):
        dst[o + 1 + k] = (v >> (8 * (n - 1 - k))) & 0xFF
    return o + 1 + n


@kernel
def _int(dst: np.ndarray, o: int, v: int) -> int:
    """A msgpack int in its smallest encoding (as msgpack-python writes it) -> next offset."""
    if 0 <= v < 128 or -32 <= v < 0:
        dst[o] = v & 0xFF
        return o + 1
    if v >= 0:
        if v < 1 << 8:
            return _tagged(dst, o, 0xCC, v, 1)
        if v < 1 << 16:
            return _tagged(dst, o, 0xCD, v, 2)
        if v < 1 << 32:
            return _tagged(dst, o, 0xCE, v, 4)
        return _tagged(dst, o, 0xCF, v, 8)
    if v >= -(1 << 7):
        return _tagged(dst, o, 0xD0, v, 1)
    if v >= -(1 << 15):
        return _tagged(dst, o, 0xD1, v, 2)
    if v >= -(1 << 31):
        return _tagged(dst, o, 0xD2, v, 4)
    return _tagged(dst, o, 0xD3, v, 8)


@kernel
def _key(dst: np.ndarray, o: int, keys: np.ndarray, at: np.ndarray, k: int) -> int:
    """Key ``k`` of the packed ``keys`` (offsets ``at``) at ``dst[o]`` -> next offset."""
    for i in range(at[k], at[k + 1]):
        dst[o] = keys[i]
        o += 1
    return o


@kernel
def _array_header(dst: np.ndarray, o: int, n: int) -> int:
    if n < 16:
        dst[o] = 0x90 | n
        return o + 1
    if n < 1 << 16:
        return _tagged(dst, o, 0xDC, n, 2)
    return _tagged(dst, o, 0xDD, n, 4)


@kernel
def _pair(dst: np.ndarray, o: int, a: float, b: float) -> int:
    dst[o] = 0x92
    return _f64(dst, _f64(dst, o + 1, a), b)


@short_kernel
def _write(
    dst: np.ndarray,
    prefix: np.ndarray,
    seq: int,
    stamp: float,
    scan_time: float,
    scan_counter: int,
    rows: np.ndarray,
    ints: np.ndarray,
    cov: np.ndarray,
) -> int:
    """The lines message into ``dst`` -> its length in bytes. ``dst`` must hold the prefix,
    :data:`_HEAD_MAX` and :data:`_LINE_MAX` per line (nothing is checked: compiled code writes
    past the end of an array as C does). The packed keys are module constants (numba compiles
    them in)."""
    head_keys, head_at = _HEAD_KEY_BYTES, _HEAD_KEY_AT
    line_keys, line_at = _LINE_KEY_BYTES, _LINE_KEY_AT
    o = 0
    for i in range(prefix.shape[0]):
        dst[o] = prefix[i]
        o += 1
    o = _int(dst, _key(dst, o, head_keys, head_at, 0), seq)
    o = _f64(dst, _key(dst, o, head_keys, head_at, 1), stamp)
    o = _int(dst, _key(dst, o, head_keys, head_at, 2), seq)
    o = _f64(dst, _key(dst, o, head_keys, head_at, 3), scan_time)
    o = _int(dst, _key(dst, o, head_keys, head_at, 4), scan_counter)
    o = _array_header(dst, _key(dst, o, head_keys, head_at, 5), rows.shape[0])
    for i in range(rows.shape[0]):
        dst[o] = 0x89  # a map of 9
        o = _pair(dst, _key(dst, o + 1, line_keys, line_at, 0), rows[i, 0], rows[i, 1])
        o = _pair(dst, _key(dst, o, line_keys, line_at, 1), rows[i, 2], rows[i, 3])
        o = _f64(dst, _key(dst, o, line_keys, line_at, 2), rows[i, 4])
        o = _f64(dst, _key(dst, o, line_keys, line_at, 3), rows[i, 5])
        o = _key(dst, o, line_keys, line_at, 4)
        dst[o] = 0x92
        o = _pair(dst, o + 1, cov[i, 0, 0], cov[i, 0, 1])
        o = _pair(dst, o, cov[i, 1, 0], cov[i, 1, 1])
        o = _int(dst, _key(dst, o, line_keys, line_at, 5), ints[i, 0])
        o = _f64(dst, _key(dst, o, line_keys, line_at, 6), rows[i, 6])
        o = _int(dst, _key(dst, o, line_keys, line_at, 7), ints[i, 1])
        o = _int(dst, _key(dst, o, line_keys, line_at, 8), ints[i, 2])
    return o


def _check(rows: LineRows) -> None:
    """:class:`~service.schema.SchemaError` unless ``rows`` are as the kernels give them (the
    compiled pass reads them unchecked): C-contiguous float64 ``(K, 7)``, int64 ``(K, 3)``,
    float64 ``(K, 2, 2)``."""
    k = rows.rows.shape[0]
    for a, shape, dtype in (
        (rows.rows, (k, 7), np.float64),
        (rows.ints, (k, 3), np.int64),
        (rows.cov, (k, 2, 2), np.float64),
    ):
        if a.shape != shape or a.dtype != dtype or not a.flags.c_contiguous:
            raise schema.SchemaError(
                f"line rows: expected C-contiguous {np.dtype(dtype).name} {shape}, "
                f"got {a.dtype.name} {a.shape}"
            )


class LinesPacker:
    """The lines messages of sensor ``sensor``: :meth:`pack` gives the bytes of
    ``schema.LinesMsg.pack(rows.lines(), scan, sensor, seq, seq)``. One per pipeline thread (it
    reuses its buffer)."""

    def __init__(self, sensor: str) -> None:
        self.sensor = sensor
        head = {"v": schema.SCHEMA_VERSION, "sensor": sensor}
        # a map of 8: "v" and "sensor", then the _HEAD_KEYS the kernel writes
        fixed = msgpack.packb(head, use_bin_type=True)[1:]
        self._prefix = np.frombuffer(
            bytes([0x80 | (len(head) + len(_HEAD_KEYS))]) + fixed, np.uint8
        )
        self._dst = np.empty(0, np.uint8)

    def pack(self, rows: LineRows, scan: Scan, seq: int) -> bytes:
        """The msgpack of the lines message of ``scan`` (``seq`` and ``scan_seq`` both ``seq``)."""
        if not _LITTLE_ENDIAN:
            return schema.LinesMsg.pack(rows.lines(), scan, self.sensor, seq, seq)
        return self.pack_fields(rows, seq, scan.stamp, scan.scan_time, scan.scan_counter)

    def pack_fields(
        self, rows: LineRows, seq: int, stamp: float, scan_time: float, scan_counter: int
    ) -> bytes:
        """:meth:`pack` of a scan's fields (host Unix s, the device's scan counter); ``rows`` as
        the kernels give them (:class:`~service.schema.SchemaError` otherwise)."""
        need = self._prefix.shape[0] + _HEAD_MAX + _LINE_MAX * rows.rows.shape[0]
        if self._dst.shape[0] < need:
            self._dst = np.empty(max(need, 4096), np.uint8)
        _check(rows)
        n = _write(
            self._dst,
            self._prefix,
            int(seq),
            float(stamp),
            float(scan_time),
            int(scan_counter),
            rows.rows,
            rows.ints,
            rows.cov,
        )
        return self._dst[:n].tobytes()


def warm() -> float:
    """Compile the kernel (or load it from numba's cache) -> the seconds that took."""
    t0 = time.perf_counter()
    rows = LineRows(np.zeros((1, 7)), np.zeros((1, 3), np.int64), np.zeros((1, 2, 2)))
    LinesPacker("warm").pack_fields(rows, 0, 0.0, 0.0, 0)
    return time.perf_counter() - t0
