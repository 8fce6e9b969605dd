"""LMDscandata (``sRA`` / ``sSN``): the scan telegram body, decoded to numpy and encoded back.

Layout per cola-lms1xx.md section 4 (offsets there are CoLa-B telegram offsets). Both dialects
decode to the same :class:`ScanData`, and encoding a decoded scan gives back the bytes it came
from (CoLa-B always; CoLa-A when the sender wrote canonical hex, as devices do).

Speed: CoLa-B uses one cached :class:`struct.Struct` for the 38-byte header and
``numpy.frombuffer`` for channel data (no per-value Python). A CoLa-A telegram in plain hex
(what devices send) is rewritten as its CoLa-B bytes by one compiled pass
(:mod:`driver.cola.a_to_b`, which also hands over a lone distance channel's values and ranges
in m) and read as CoLa-B; anything else goes token by token
(:func:`_scan_a_careful`). The daemon sleeps ~18 ms between scans, after which every distinct
code path is slow again (a cold cache in this VM), so the fast paths keep the number of
distinct operations small rather than the arithmetic.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from driver.cola import values as num
from driver.cola.layouts import ACursor, Field, cstruct, register
from driver.cola.telegram import DeviceTime, fast_new
from driver.errors import DecodeError, LocalProtocolError


@dataclass(frozen=True, eq=False)
class Channel:
    """One data channel of a scan (``DIST1``, ``RSSI1``, ...).

    ``scale`` and ``offset`` are the float32 factors (distance = raw * scale mm + offset);
    ``start_angle`` the first beam's device angle and ``step`` the beam spacing, both in
    1/10000 deg; ``values`` the raw ``(N,)`` read-only array as sent (uint16 for 16-bit channels,
    uint8 for 8-bit ones); ``bits`` 16 or 8. ``metres``: of a distance channel, the ranges in m
    ``(N,)`` float32 (NaN where a value is 0) when the decoder made them on the way (the
    compiled CoLa-A pass), else ``None``; not an ``__init__`` argument, so
    :func:`dataclasses.replace` (new values) drops them.
    """

    name: str
    scale: float
    offset: float
    start_angle: int
    step: int
    values: np.ndarray
    bits: int = 16
    metres: np.ndarray | None = dataclasses.field(default=None, init=False, compare=False)

    def __repr__(self) -> str:
        return (
            f"Channel({self.name!r}, scale={self.scale}, offset={self.offset}, "
            f"start_angle={self.start_angle}, step={self.step}, n={len(self.values)}, "
            f"bits={self.bits})"
        )


#: The position block: x, y, z, rot_x, rot_y, rot_z (float32) and the uint8 rotation type.
Position = tuple[float, float, float, float, float, float, int]
#: The event block: (4-char type, uint32 encoder position, uint32 time us, int32 angle).
Event = tuple[str, int, int, int]


@dataclass(frozen=True, eq=False)
class ScanData:
    """The body of one LMDscandata telegram, every field as sent (device units).

    Counters and times: ``telegram_counter`` / ``scan_counter`` (uint16), ``time_since_startup_us``
    (device clock at scan start, uint32 us), ``time_of_transmission_us``. ``device_status``,
    ``inputs``, ``outputs`` are the two bytes as sent (low byte first). ``reserved`` is the raw
    uint16 at telegram offset 50 (the MRS layer angle). ``scan_frequency`` in 1/100 Hz,
    ``measurement_frequency`` raw (100 Hz units). ``encoders``: (position ticks, speed) pairs.
    Optional blocks are ``None`` when their flag is 0.
    """

    version: int
    device_number: int
    serial_number: int
    device_status: tuple[int, int]
    telegram_counter: int
    scan_counter: int
    time_since_startup_us: int
    time_of_transmission_us: int
    inputs: tuple[int, int]
    outputs: tuple[int, int]
    reserved: int
    scan_frequency: int
    measurement_frequency: int
    encoders: tuple[tuple[int, int], ...] = ()
    channels16: tuple[Channel, ...] = ()
    channels8: tuple[Channel, ...] = ()
    position: Position | None = None
    device_name: str | None = None
    comment: str | None = None
    timestamp: DeviceTime | None = None
    event: Event | None = None

    def channel(self, name: str) -> Channel | None:
        """The first channel called ``name`` (16-bit block first), or ``None``."""
        for c in self.channels16:
            if c.name == name:
                return c
        for c in self.channels8:
            if c.name == name:
                return c
        return None

    @property
    def channels(self) -> tuple[Channel, ...]:
        """All channels, 16-bit block then 8-bit block."""
        return self.channels16 + self.channels8

    @property
    def n_beams(self) -> int:
        """Beams of the first channel (0 without channels)."""
        ch = self.channels
        return int(ch[0].values.shape[0]) if ch else 0

    def replace(self, **changes: Any) -> ScanData:
        """A copy with some fields changed (:func:`dataclasses.replace`)."""
        return dataclasses.replace(self, **changes)

    def __repr__(self) -> str:
        chans = ", ".join(f"{c.name}x{len(c.values)}" for c in self.channels)
        return (
            f"ScanData(serial={self.serial_number}, telegram={self.telegram_counter}, "
            f"scan={self.scan_counter}, t={self.time_since_startup_us}us, [{chans}])"
        )


def channel_equal(a: Channel, b: Channel) -> bool:
    """Same name, factors (bit for bit), angles, width and values."""
    return (
        a.name == b.name
        and _f32_same(a.scale, b.scale)
        and _f32_same(a.offset, b.offset)
        and a.start_angle == b.start_angle
        and a.step == b.step
        and a.bits == b.bits
        and a.values.shape == b.values.shape
        and bool(np.array_equal(a.values, b.values))
    )


def _f32_same(x: float, y: float) -> bool:
    return cstruct("f").pack(x) == cstruct("f").pack(y)


def scan_equal(a: ScanData, b: ScanData) -> bool:
    """Every field equal, including channel array contents."""
    for f in dataclasses.fields(ScanData):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if f.name in ("channels16", "channels8"):
            if len(x) != len(y) or not all(channel_equal(p, q) for p, q in zip(x, y, strict=True)):
                return False
        elif f.name == "position" and x is not None and y is not None:
            if not all(_f32_same(p, q) for p, q in zip(x[:6], y[:6], strict=True)) or x[6] != y[6]:
                return False
        elif x != y:
            return False
    return True


def example_scan(values: np.ndarray, device_status: tuple[int, int] = (1, 0)) -> ScanData:
    """The header of the first LMS111-2021 scan (cola-lms1xx.md 4.1) with ``values`` as DIST1.

    ``values``: shape (541,) ranges (mm) from -45 deg in 0.5 deg steps; 50 Hz, time block.
    """
    return ScanData(
        version=1,
        device_number=1,
        serial_number=18090362,
        device_status=device_status,
        telegram_counter=63336,
        scan_counter=4,
        time_since_startup_us=1948810585,
        time_of_transmission_us=1948813715,
        inputs=(0, 0),
        outputs=(1, 0),
        reserved=0,
        scan_frequency=5000,
        measurement_frequency=360,
        encoders=(),
        channels16=(Channel("DIST1", 1.0, 0.0, -450000, 5000, values, 16),),
        channels8=(),
        position=None,
        device_name=None,
        comment=None,
        timestamp=DeviceTime(1970, 1, 1, 2, 55, 34, 889000),
        event=None,
    )


# --- CoLa-B ---------------------------------------------------------------------------------------

_HEAD = cstruct("HHIBBHHIIBBBBHIIH")  # version .. number of encoders (38 bytes)
_ENC = cstruct("Ih")
_H = cstruct("H")
_CHAN = cstruct("5sffiHH")  # name, scale, offset, start angle, step, count (21 bytes)
_POS = cstruct("ffffffB")
_TIME = cstruct("HBBBBBI")
_EVENT = cstruct("4sIIi")
_BE16 = np.dtype(">u2")
_new = fast_new


def _channel(
    name: str,
    scale: float,
    offset: float,
    start: int,
    step: int,
    values: np.ndarray,
    bits: int,
    metres: np.ndarray | None = None,
) -> Channel:
    """A decoded :class:`Channel` (fields as sent; no ``__init__`` per field)."""
    return _new(
        Channel,
        {
            "name": name,
            "scale": scale,
            "offset": offset,
            "start_angle": start,
            "step": step,
            "values": values,
            "bits": bits,
            "metres": metres,
        },
    )


def _device_time(y: int, mo: int, d: int, h: int, mi: int, sec: int, us: int) -> DeviceTime:
    """A decoded :class:`DeviceTime` (fields as sent; no ``__init__`` per field)."""
    return _new(
        DeviceTime,
        {
            "year": y,
            "month": mo,
            "day": d,
            "hour": h,
            "minute": mi,
            "second": sec,
            "microsecond": us,
        },
    )


def _scan_data(
    head: Sequence[int],
    encoders: tuple[tuple[int, int], ...],
    ch16: tuple[Channel, ...],
    ch8: tuple[Channel, ...],
    position: Position | None,
    name: str | None,
    comment: str | None,
    timestamp: DeviceTime | None,
    event: Event | None,
) -> ScanData:
    """A decoded :class:`ScanData` from the 17 header values (version .. number of encoders) and
    the blocks after them (no ``__init__`` per field)."""
    return _new(
        ScanData,
        {
            "version": head[0],
            "device_number": head[1],
            "serial_number": head[2],
            "device_status": (head[3], head[4]),
            "telegram_counter": head[5],
            "scan_counter": head[6],
            "time_since_startup_us": head[7],
            "time_of_transmission_us": head[8],
            "inputs": (head[9], head[10]),
            "outputs": (head[11], head[12]),
            "reserved": head[13],
            "scan_frequency": head[14],
            "measurement_frequency": head[15],
            "encoders": encoders,
            "channels16": ch16,
            "channels8": ch8,
            "position": position,
            "device_name": name,
            "comment": comment,
            "timestamp": timestamp,
            "event": event,
        },
    )


def _time_values(t: DeviceTime) -> tuple[int, ...]:
    """Year, month, day, hour, minute, second, microsecond of ``t`` (the time block's order)."""
    return (t.year, t.month, t.day, t.hour, t.minute, t.second, t.microsecond)


def _head_values(s: ScanData) -> tuple[int, ...]:
    """The 17 header values of ``s`` (version .. number of encoders), the inverse of
    :func:`_scan_data`'s ``head``."""
    return (
        s.version,
        s.device_number,
        s.serial_number,
        s.device_status[0],
        s.device_status[1],
        s.telegram_counter,
        s.scan_counter,
        s.time_since_startup_us,
        s.time_of_transmission_us,
        s.inputs[0],
        s.inputs[1],
        s.outputs[0],
        s.outputs[1],
        s.reserved,
        s.scan_frequency,
        s.measurement_frequency,
        len(s.encoders),
    )


def _flag_b(buf: bytes, pos: int, end: int, what: str) -> tuple[int, int]:
    if pos + 2 > end:
        raise DecodeError(f"LMDscandata ends before the {what} flag")
    flag = _H.unpack_from(buf, pos)[0]
    if flag > 1:
        raise DecodeError(f"LMDscandata {what} flag is {flag}")
    return flag, pos + 2


def _channels_b(buf: bytes, pos: int, end: int, bits: int) -> tuple[tuple[Channel, ...], int]:
    if pos + 2 > end:
        raise DecodeError(f"LMDscandata ends before the {bits}-bit channel count")
    count = _H.unpack_from(buf, pos)[0]
    pos += 2
    width = bits >> 3
    chans = []
    for _ in range(count):
        if pos + 21 > end:
            raise DecodeError(f"LMDscandata ends inside a {bits}-bit channel header")
        name, scale, offset, start, step, n = _CHAN.unpack_from(buf, pos)
        pos += 21
        stop = pos + n * width
        if stop > end:
            raise DecodeError(f"LMDscandata channel {name!r}: {n} values run past the end")
        if bits == 16:
            values = np.frombuffer(buf, _BE16, n, pos).astype(np.uint16)
            values.setflags(write=False)
        else:
            values = np.frombuffer(buf, np.uint8, n, pos)  # a view of immutable bytes
        chans.append(_channel(name.decode("latin-1"), scale, offset, start, step, values, bits))
        pos = stop
    return tuple(chans), pos


def _text_b(buf: bytes, pos: int, end: int, what: str) -> tuple[str, int]:
    if pos + 1 > end:
        raise DecodeError(f"LMDscandata ends before the {what} length")
    n = buf[pos]
    pos += 1
    if pos + n > end:
        raise DecodeError(f"LMDscandata {what} runs past the end")
    return buf[pos : pos + n].decode("latin-1"), pos + n


def decode_scan_b(
    buf: bytes, pos: int, end: int, first: tuple[np.ndarray, np.ndarray] | None = None
) -> ScanData:
    """Decode the CoLa-B LMDscandata arguments ``buf[pos:end]``; all bytes must be used.
    ``first``: the values of a lone 16-bit channel and their ranges in m, already decoded (by
    the compiled CoLa-A pass, from these bytes)."""
    if pos + 38 > end:
        raise DecodeError(f"LMDscandata of {end - pos} bytes is shorter than its header")
    head = _HEAD.unpack_from(buf, pos)
    n_enc = head[16]
    pos += 38
    if n_enc:
        if pos + 6 * n_enc > end:
            raise DecodeError("LMDscandata ends inside the encoder block")
        encoders = tuple(_ENC.unpack_from(buf, pos + 6 * k) for k in range(n_enc))
        pos += 6 * n_enc
    else:
        encoders = ()
    if buf.startswith(b"\x00\x01", pos) and pos + 23 <= end:
        # one 16-bit channel (the usual LMS1xx scan): inline of _channels_b
        cname, scale, offset, start, step, n = _CHAN.unpack_from(buf, pos + 2)
        pos += 23
        stop = pos + 2 * n
        if stop > end:
            raise DecodeError(f"LMDscandata channel {cname!r}: {n} values run past the end")
        metres = None
        if first is not None and first[0].shape[0] == n:
            values, metres = first
            metres.setflags(write=False)
        else:
            values = np.frombuffer(buf, _BE16, n, pos).astype(np.uint16)
        values.setflags(write=False)
        ch16: tuple[Channel, ...] = (
            _channel(cname.decode("latin-1"), scale, offset, start, step, values, 16, metres),
        )
        pos = stop
    else:
        ch16, pos = _channels_b(buf, pos, end, 16)
    if buf.startswith(b"\x00\x00", pos):  # no 8-bit channels (the usual LMS1xx scan)
        ch8: tuple[Channel, ...] = ()
        pos += 2
    else:
        ch8, pos = _channels_b(buf, pos, end, 8)
    rest = end - pos
    position = name = comment = timestamp = event = None
    if rest == 21 and buf.startswith(_ONLY_TIME, pos) and buf.endswith(b"\x00\x00", 0, end):
        # the common tail: no position, name, comment, event; a time block
        y, mo, d, h, mi, sec, us = _TIME.unpack_from(buf, pos + 8)
        timestamp = _device_time(y, mo, d, h, mi, sec, us)
    elif not (rest == 10 and buf.endswith(_NO_BLOCKS, 0, end)):
        position, name, comment, timestamp, event = _tail_b(buf, pos, end)
    return _scan_data(head, encoders, ch16, ch8, position, name, comment, timestamp, event)


_ONLY_TIME = b"\x00\x00\x00\x00\x00\x00\x00\x01"
_NO_BLOCKS = b"\x00" * 10


def _tail_b(buf: bytes, pos: int, end: int) -> tuple[Any, Any, Any, Any, Any]:
    """Position, name, comment, time and event blocks (each a uint16 flag + block)."""
    flag, pos = _flag_b(buf, pos, end, "position")
    position = None
    if flag:
        if pos + 25 > end:
            raise DecodeError("LMDscandata ends inside the position block")
        position = _POS.unpack_from(buf, pos)
        pos += 25
    flag, pos = _flag_b(buf, pos, end, "name")
    name = None
    if flag:
        name, pos = _text_b(buf, pos, end, "device name")
    flag, pos = _flag_b(buf, pos, end, "comment")
    comment = None
    if flag:
        comment, pos = _text_b(buf, pos, end, "comment")
    flag, pos = _flag_b(buf, pos, end, "time")
    timestamp = None
    if flag:
        if pos + 11 > end:
            raise DecodeError("LMDscandata ends inside the time block")
        timestamp = _device_time(*_TIME.unpack_from(buf, pos))
        pos += 11
    flag, pos = _flag_b(buf, pos, end, "event")
    event = None
    if flag:
        if pos + 16 > end:
            raise DecodeError("LMDscandata ends inside the event block")
        etype, epos, etime, eangle = _EVENT.unpack_from(buf, pos)
        event = (etype.decode("latin-1"), epos, etime, eangle)
        pos += 16
    if pos != end:
        raise DecodeError(f"LMDscandata: {end - pos} bytes left over after the event block")
    return position, name, comment, timestamp, event


def _lpe(what: str, exc: Exception) -> LocalProtocolError:
    return LocalProtocolError(f"LMDscandata {what}: {exc}")


def encode_scan_b(s: ScanData) -> bytes:
    """The CoLa-B LMDscandata arguments of ``s``."""
    try:
        out = [_HEAD.pack(*_head_values(s))]
        out.extend(_ENC.pack(p, v) for p, v in s.encoders)
    except Exception as exc:  # struct.error, TypeError, IndexError
        raise _lpe("header", exc) from exc
    for chans, bits in ((s.channels16, 16), (s.channels8, 8)):
        out.append(_H.pack(len(chans)))
        for c in chans:
            out.append(_chan_head_b(c))
            out.append(_values(c, bits).astype(_BE16 if bits == 16 else np.uint8).tobytes())
    try:
        if s.position is None:
            out.append(b"\x00\x00")
        else:
            out.append(b"\x00\x01" + _POS.pack(*s.position))
        for text in (s.device_name, s.comment):
            if text is None:
                out.append(b"\x00\x00")
            else:
                raw = text.encode("latin-1")
                if len(raw) > 255:
                    raise ValueError(f"{text!r} is longer than 255 characters")
                out.append(b"\x00\x01" + bytes((len(raw),)) + raw)
        if s.timestamp is None:
            out.append(b"\x00\x00")
        else:
            out.append(b"\x00\x01" + _TIME.pack(*_time_values(s.timestamp)))
        if s.event is None:
            out.append(b"\x00\x00")
        else:
            etype, epos, etime, eangle = s.event
            out.append(b"\x00\x01" + _EVENT.pack(_type4(etype), epos, etime, eangle))
    except LocalProtocolError:
        raise
    except Exception as exc:
        raise _lpe("blocks", exc) from exc
    return b"".join(out)


def _type4(etype: str) -> bytes:
    raw = etype.encode("latin-1")
    if len(raw) != 4 or b" " in raw:
        raise LocalProtocolError(f"LMDscandata event type {etype!r} must be 4 characters")
    return raw


def _values(c: Channel, bits: int) -> np.ndarray:
    v = np.asarray(c.values)
    if v.ndim != 1:
        raise LocalProtocolError(f"channel {c.name}: values must be 1-D, got shape {v.shape}")
    if c.bits != bits:
        raise LocalProtocolError(f"channel {c.name}: {c.bits}-bit channel in the {bits}-bit block")
    if v.dtype.kind not in "ui":
        raise LocalProtocolError(f"channel {c.name}: values must be integers, got {v.dtype}")
    if v.size and (int(v.min()) < 0 or int(v.max()) >> bits):
        raise LocalProtocolError(f"channel {c.name}: values outside uint{bits}")
    if len(v) > 0xFFFF:
        raise LocalProtocolError(f"channel {c.name}: {len(v)} values (max 65535)")
    return v


def _chan_head_b(c: Channel) -> bytes:
    raw = c.name.encode("latin-1")
    if len(raw) != 5:
        raise LocalProtocolError(f"channel name {c.name!r} must be 5 characters")
    try:
        return _CHAN.pack(raw, c.scale, c.offset, c.start_angle, c.step, len(c.values))
    except Exception as exc:
        raise _lpe(f"channel {c.name}", exc) from exc


# --- CoLa-A -----------------------------------------------------------------------------------


def _channels_a(cur: ACursor, bits: int) -> tuple[Channel, ...]:
    tok = cur.token
    chans = []
    for _ in range(num.parse_a_uint(tok(), 16)):
        name = tok().decode("latin-1")
        scale, offset = num.parse_a_float(tok()), num.parse_a_float(tok())
        start, step, n = (
            num.parse_a_int(tok(), 32),
            num.parse_a_uint(tok(), 16),
            num.parse_a_uint(tok(), 16),
        )
        values = np.array([num.parse_a_uint(tok(), bits) for _ in range(n)], _DTYPE[bits])
        values.flags.writeable = False
        chans.append(_channel(name, scale, offset, start, step, values, bits))
    return tuple(chans)


_DTYPE = {16: np.dtype(np.uint16), 8: np.dtype(np.uint8)}


def _flag_a(cur: ACursor, what: str) -> int:
    flag = num.parse_a_uint(cur.token(), 16)
    if flag > 1:
        raise DecodeError(f"LMDscandata {what} flag is {flag}")
    return flag


#: bit widths of the 17 header tokens (version .. number of encoders)
_HEAD_BITS = (16, 16, 32, 8, 8, 16, 16, 32, 32, 8, 8, 8, 8, 16, 32, 32, 16)


@functools.cache
def _a_to_b() -> Callable[[bytes, int, int, np.ndarray], tuple[int, np.ndarray, np.ndarray]]:
    """The compiled pass :func:`driver.cola.a_to_b.a_to_b_scan`, imported with the first CoLa-A
    scan (numba is not loaded with the codec) and then bound (no import per scan)."""
    from driver.cola.a_to_b import a_to_b_scan

    return a_to_b_scan


def _scan_a_fast(data: bytes, pos: int, end: int) -> ScanData | None:
    """Decode ``data[pos:end]`` through its CoLa-B bytes (:mod:`driver.cola.a_to_b`, compiled)
    when every token is plain hex, else ``None``: :func:`decode_scan_a` then parses it
    carefully (so the errors come from one place)."""
    dst = np.empty(2 * (end - pos) + 64, np.uint8)
    n, values, metres = _a_to_b()(data if type(data) is bytes else bytes(data), pos, end, dst)
    if n < 0:
        return None
    return decode_scan_b(dst[:n].tobytes(), 0, n, (values, metres) if values.shape[0] else None)


def decode_scan_a(data: bytes, pos: int, end: int) -> ScanData:
    """Decode CoLa-A LMDscandata arguments ``data[pos:end]``; every token must be used."""
    scan = _scan_a_fast(data, pos, end)
    return scan if scan is not None else _scan_a_careful(data, pos, end)


def _scan_a_careful(data: bytes, pos: int, end: int) -> ScanData:
    """:func:`decode_scan_a` token by token with a cursor: unusual telegrams (decimal tokens,
    channel names not of 5 characters) and every malformed one (the precise error)."""
    cur = ACursor(data, pos, end)
    tok = cur.token
    head = [num.parse_a_uint(tok(), b) for b in _HEAD_BITS]
    n_enc = head[16]
    encoders = tuple(
        (num.parse_a_uint(tok(), 32), num.parse_a_int(tok(), 16)) for _ in range(n_enc)
    )
    ch16 = _channels_a(cur, 16)
    ch8 = _channels_a(cur, 8)
    position, name, comment, timestamp, event = _tail_a(cur)
    if not cur.at_end():
        raise DecodeError(f"CoLa-A LMDscandata: {cur.tokens_left()} tokens left over")
    return _scan_data(head, encoders, ch16, ch8, position, name, comment, timestamp, event)


_TIME_BITS = (16, 8, 8, 8, 8, 8, 32)


def _tail_a(cur: ACursor) -> tuple[Any, Any, Any, Any, Any]:
    """Position, name, comment, time and event blocks, token by token."""
    tok = cur.token
    position = None
    if _flag_a(cur, "position"):
        position = (*tuple(num.parse_a_float(tok()) for _ in range(6)), num.parse_a_uint(tok(), 8))
    name = None
    if _flag_a(cur, "name"):
        name = cur.chars(num.parse_a_uint(tok(), 8)).decode("latin-1")
    comment = None
    if _flag_a(cur, "comment"):
        comment = cur.chars(num.parse_a_uint(tok(), 8)).decode("latin-1")
    timestamp = None
    if _flag_a(cur, "time"):
        timestamp = DeviceTime(*(num.parse_a_uint(tok(), b) for b in _TIME_BITS))
    event = None
    if _flag_a(cur, "event"):
        event = (
            tok().decode("latin-1"),
            num.parse_a_uint(tok(), 32),
            num.parse_a_uint(tok(), 32),
            num.parse_a_int(tok(), 32),
        )
    return position, name, comment, timestamp, event


_HEX_TABLE: list[str] = []


def _hex_table() -> list[str]:
    if not _HEX_TABLE:
        _HEX_TABLE.extend(f"{i:X}" for i in range(65536))
    return _HEX_TABLE


def _text_a(text: str, what: str) -> list[str]:
    raw = text.encode("latin-1")
    if len(raw) > 255 or any(c < 0x20 or c > 0x7E for c in raw):
        raise LocalProtocolError(f"LMDscandata {what} {text!r} cannot be sent in CoLa-A")
    return ["1", f"{len(raw):X}", text] if raw else ["1", "0"]


def encode_scan_a(s: ScanData) -> bytes:
    """The CoLa-A LMDscandata arguments of ``s`` (hex per 8.6)."""
    u = num.format_a_uint
    try:
        toks = [u(v, b) for v, b in zip(_head_values(s), _HEAD_BITS, strict=True)]
        for p, v in s.encoders:
            toks.append(u(p, 32))
            toks.append(num.format_a_int(v, 16))
    except (TypeError, IndexError) as exc:
        raise _lpe("header", exc) from exc
    table = _hex_table()
    for chans, bits in ((s.channels16, 16), (s.channels8, 8)):
        toks.append(u(len(chans), 16))
        for c in chans:
            _chan_head_b(c)  # validates name and widths
            values = _values(c, bits)
            toks += [
                c.name,
                num.format_a_float(c.scale),
                num.format_a_float(c.offset),
                num.format_a_int(c.start_angle, 32),
                u(c.step, 16),
                u(len(values), 16),
            ]
            if len(values):
                toks.append(" ".join([table[v] for v in values.tolist()]))
    if s.position is None:
        toks.append("0")
    else:
        toks.append("1")
        toks += [num.format_a_float(x) for x in s.position[:6]]
        toks.append(u(s.position[6], 8))
    for text, what in ((s.device_name, "name"), (s.comment, "comment")):
        toks += ["0"] if text is None else _text_a(text, what)
    t = s.timestamp
    if t is None:
        toks.append("0")
    else:
        toks.append("1")
        toks += [u(v, b) for v, b in zip(_time_values(t), _TIME_BITS, strict=True)]
    if s.event is None:
        toks.append("0")
    else:
        etype, epos, etime, eangle = s.event
        toks += ["1", _type4(etype).decode(), u(epos, 32), u(etime, 32)]
        toks.append(num.format_a_int(eangle, 32))
    return " ".join(toks).encode("latin-1")


# --- the registry field -------------------------------------------------------------------------


class ScanField(Field):
    """The whole LMDscandata body as one :class:`ScanData` value."""

    name = "scan"

    def dec_b(self, buf: bytes, pos: int, end: int, out: list[Any]) -> int:
        out.append(decode_scan_b(buf, pos, end))
        return end

    def dec_a(self, cur: ACursor, out: list[Any]) -> None:
        out.append(decode_scan_a(cur.data, cur.pos, cur.end))
        cur.pos = cur.end

    def _scan(self, it: Any) -> ScanData:
        try:
            v = next(it)
        except StopIteration:
            raise LocalProtocolError("LMDscandata needs a ScanData argument") from None
        if not isinstance(v, ScanData):
            raise LocalProtocolError(f"LMDscandata argument {v!r} is not a ScanData")
        return v

    def enc_b(self, it: Any, out: list[bytes]) -> None:
        out.append(encode_scan_b(self._scan(it)))

    def enc_a(self, it: Any, out: list[str]) -> None:
        out.append(encode_scan_a(self._scan(it)).decode("latin-1"))

    def describe(self, it: Any, out: dict[str, Any]) -> None:
        out["scan"] = next(it)


def _register() -> None:
    from driver.cola.layouts import Layout

    lay = Layout(ScanField())
    lay.whole_b = decode_scan_b
    lay.whole_a = decode_scan_a
    register("sRA", "LMDscandata", lay)
    register("sSN", "LMDscandata", lay)


_register()
