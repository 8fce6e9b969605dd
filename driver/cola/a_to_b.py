"""CoLa-A LMDscandata arguments rewritten as their CoLa-B bytes in one compiled pass.

Parsing the 1,100 hex tokens of a 1081-beam CoLa-A scan in Python takes 0.09 ms back to back
but 0.3 to 0.4 ms after the 40 ms a reader sleeps between scans (cold caches). This kernel
writes the same fields as CoLa-B arguments, which :func:`~driver.cola.scandata.decode_scan_b`
then reads, so both dialects end in one decoder (:func:`a_to_b_scan` also hands over the
values and ranges of the usual lone distance channel). It takes what devices send: every
number in plain hex (leading zeros allowed) and within its field, channel names of 5
characters and event types of 4, every block. For anything else (decimal numbers, other
names) it returns -1 and the caller parses token by token, which also gives the precise error.
Its entry point keeps the GIL while it runs (:func:`scanseg.jit.short_kernel`).
"""

from __future__ import annotations

import time

import numpy as np

# the CoLa-B layout: the header's and time block's fields, the encoder and channel blocks
from driver.cola.scandata import _CHAN, _ENC, _HEAD, _HEAD_BITS, _TIME_BITS
from scanseg.jit import kernel, short_kernel

#: the value of every byte as a hex digit; -1 for a space, -2 for any other non-digit
_DIGIT = np.full(256, -2, np.int8)
_DIGIT[32] = -1
_DIGIT[list(b"0123456789ABCDEF")] = range(16)
_DIGIT[list(b"abcdef")] = range(10, 16)
_DIGIT.flags.writeable = False

#: sizes and byte offsets in the CoLa-B arguments, from scandata's structs: the header, an
#: encoder, the encoder count (the header's last field); in a channel block (from its start:
#: the channel count, then _CHAN) the name's width, the value count and the first value
_HEAD_BYTES = _HEAD.size
_ENC_BYTES = _ENC.size
_N_ENC_AT = _HEAD_BYTES - 2
_NAME_BYTES = 5
_COUNT_AT = 2 + _CHAN.size - 2  # from the block start: the channel count, then _CHAN
_VALUES_AT = 2 + _CHAN.size


@kernel
def _hex(src: bytes, i: int, end: int) -> tuple[int, int]:
    """The hex token at ``src[i:]`` -> (value, index after it); value -1 when it is empty, has a
    non-hex character or more than 15 digits. The token ends at a space or at ``end``."""
    v = 0
    j = i
    while j < end:
        d = _DIGIT[src[j]]
        if d < 0:
            if d == -1:
                break
            return -1, j
        v = v * 16 + d
        j += 1
    if j == i or j - i > 15:
        return -1, j
    return v, j


@kernel
def _put(dst: np.ndarray, o: int, v: int, bits: int) -> int:
    """``v`` as a big-endian field of ``bits`` bits at ``dst[o:]`` -> the index after it."""
    for k in range(bits >> 3):
        dst[o + k] = (v >> (bits - 8 - 8 * k)) & 0xFF
    return o + (bits >> 3)


@kernel
def _field(
    src: bytes, i: int, end: int, dst: np.ndarray, o: int, bits: int
) -> tuple[int, int, int]:
    """The hex token at ``src[i:]`` as a big-endian field of ``bits`` bits at ``dst[o:]`` ->
    (its value, the index after it and its space, the index after the field); value -1 when
    the token is not plain hex within ``bits``. After the last token the index is ``end + 1``.
    """
    v, j = _hex(src, i, end)
    if v < 0 or v >> bits:
        return -1, i, o
    return v, j + 1, _put(dst, o, v, bits)


@kernel
def _chars(
    src: bytes, i: int, end: int, dst: np.ndarray, o: int, n: int, token: bool
) -> tuple[int, int]:
    """``n`` characters at ``src[i:]`` copied to ``dst[o:]`` -> (the index after them and their
    space, the index after the copy); -1 when they do not end at a space or at ``end``, or
    (``token``: a fixed-width token, not a string) when one of them is a space."""
    if i + n > end or (i + n < end and src[i + n] != 32):
        return -1, o
    for k in range(n):
        if token and src[i + k] == 32:
            return -1, o
        dst[o + k] = src[i + k]
    return i + n + 1, o + n


@kernel
def a_to_b(src: bytes, pos: int, end: int, dst: np.ndarray) -> int:
    """The CoLa-B bytes of the CoLa-A arguments ``src[pos:end]`` into ``dst`` (uint8, at least
    ``2 * (end - pos) + 64`` long) -> their length, or -1 when the telegram is not a usual one.
    """
    i, o, v = pos, 0, 0
    for f in range(17):  # the header; its last field is the number of encoders
        v, i, o = _field(src, i, end, dst, o, _HEAD_BITS[f])
        if v < 0:
            return -1
    for e in range(2 * v):  # position uint32, speed int16 (two's complement hex)
        v, i, o = _field(src, i, end, dst, o, 16 if e & 1 else 32)
        if v < 0:
            return -1
    for bits in (16, 8):
        count, i, o = _field(src, i, end, dst, o, 16)
        if count < 0:
            return -1
        for _ in range(count):
            i, o = _chars(src, i, end, dst, o, _NAME_BYTES, True)  # the name
            if i < 0:
                return -1
            for f in range(5):  # scale, offset (float32 bits), start angle, step, count
                start = i
                v, i, o = _field(src, i, end, dst, o, 32 if f < 3 else 16)
                if v < 0 or (f < 2 and i - start != 9):
                    return -1
            for _ in range(v):  # the values: _field, with the byte writes unrolled
                x, j = _hex(src, i, end)
                if x < 0 or x >> bits:
                    return -1
                if bits == 16:
                    dst[o] = x >> 8
                    o += 1
                dst[o] = x & 0xFF
                o += 1
                i = j + 1
    for block in range(5):  # position, name, comment, time, event: a flag, then the block
        flag, i, o = _field(src, i, end, dst, o, 16)
        if flag < 0 or flag > 1:
            return -1
        if flag and block == 0:  # 6 float32 (8 digits each), a uint8
            for f in range(7):
                start = i
                v, i, o = _field(src, i, end, dst, o, 8 if f == 6 else 32)
                if v < 0 or (f < 6 and i - start != 9):
                    return -1
        elif flag and block < 3:  # a string: its uint8 length, then its characters
            n, i, o = _field(src, i, end, dst, o, 8)
            if n < 0:
                return -1
            i, o = _chars(src, i, end, dst, o, n, False) if n else (i, o)
        elif flag and block == 3:
            for f in range(7):
                v, i, o = _field(src, i, end, dst, o, _TIME_BITS[f])
                if v < 0:
                    return -1
        elif flag:  # the event: a 4-character type, uint32, uint32, int32
            i, o = _chars(src, i, end, dst, o, 4, True)
            if i < 0:  # before the fields read on from it
                return -1
            for _ in range(3):
                v, i, o = _field(src, i, end, dst, o, 32)
                if v < 0:
                    return -1
        if i < 0:
            return -1
    return o if i == end + 1 else -1


@kernel
def _be(dst: np.ndarray, o: int, n: int) -> int:
    """The big-endian unsigned field of ``n`` bytes at ``dst[o:]``."""
    v = 0
    for k in range(n):
        v = (v << 8) | dst[o + k]
    return v


_DIST = np.frombuffer(b"DIST", np.uint8)


@short_kernel
def a_to_b_scan(
    src: bytes, pos: int, end: int, dst: np.ndarray
) -> tuple[int, np.ndarray, np.ndarray]:
    """:func:`a_to_b`, and when the scan has one 16-bit channel and it is a distance channel
    (``DIST...``, the usual LMS1xx scan) also its values ``(N,)`` uint16 and the ranges they
    give ``(N,)`` float32 m: ``float32(value) * float32(scale * 0.001)`` plus the float32
    offset when it is not 0, NaN where the value is 0, the float32 arithmetic of
    :class:`~driver.lms100._Converter` bit for bit. -> ``(length or -1, values, ranges)``; the
    arrays are empty for any other scan. The decoder and the converter then skip three numpy
    steps that are slow after a reader's sleep (1081 beams: decode stage p50 0.337 -> 0.311 ms
    in ``bench pipeline``, four runs each in turn).
    """
    o = a_to_b(src, pos, end, dst)
    if o < 0:
        return o, np.empty(0, np.uint16), np.empty(0, np.float32)
    p = _HEAD_BYTES + _ENC_BYTES * _be(dst, _N_ENC_AT, 2)  # the 16-bit channel block
    if _be(dst, p, 2) != 1:
        return o, np.empty(0, np.uint16), np.empty(0, np.float32)
    for k in range(4):
        if dst[p + 2 + k] != _DIST[k]:
            return o, np.empty(0, np.uint16), np.empty(0, np.float32)
    q = p + 2 + _NAME_BYTES  # after the count and the name: scale, offset (float32 bits), ...
    bits = np.empty(2, np.uint32)
    bits[0] = _be(dst, q, 4)
    bits[1] = _be(dst, q + 4, 4)
    factors = bits.view(np.float32)
    scale = np.float32(np.float64(factors[0]) * 0.001)
    offset = factors[1]
    n = _be(dst, p + _COUNT_AT, 2)
    at = p + _VALUES_AT
    values = np.empty(n, np.uint16)
    metres = np.empty(n, np.float32)
    for i in range(n):
        raw = _be(dst, at + 2 * i, 2)
        values[i] = raw
        if raw == 0:
            metres[i] = np.nan
        elif offset != 0:
            metres[i] = np.float32(raw) * scale + offset
        else:
            metres[i] = np.float32(raw) * scale
    return o, values, metres


def warm() -> float:
    """Compile the kernels (or load them from numba's cache) -> the seconds that took."""
    t0 = time.perf_counter()
    a_to_b_scan(b"0", 0, 1, np.zeros(66, np.uint8))
    return time.perf_counter() - t0
