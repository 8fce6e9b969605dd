"""The value-layout registry: one description per ``(kind, name)``, both dialects from it.

A layout is a sequence of fields. Decoding yields a flat tuple of typed values, in order:

* integers (:class:`Int`), floats (:class:`Float32`), strings (:class:`Str`);
* :class:`Repeat` (a count, then count x items) is *flattened*: the count is one value, then the
  items' values follow (``LMPoutputRange`` -> ``(1, 5000, -450000, 2250000)``);
* :class:`Opt` (a uint16 flag, then a block when the flag is 1) is *one* value: ``None`` when the
  flag is 0, else the block (a :class:`~driver.cola.telegram.DeviceTime`, a single value, or a
  tuple of the block's values);
* custom fields (the LMDscandata body, LIDoutputstate's output list) yield one object each.

So ``request_method("mLMPsetscancfg", 5000, 1, 5000, -450000, 2250000)`` encodes in both
dialects, and decoding its CoLa-A or CoLa-B bytes gives back exactly those values.

CoLa-A encoding follows 8.6 (uppercase hex, no leading zeros; float32 as 8 digits; strings as hex
length + characters), CoLa-B is big-endian with uint16-length strings. Unknown telegrams keep
their arguments as :class:`~driver.cola.telegram.RawArgs`.
"""

from __future__ import annotations

import functools
import re
import struct
from collections.abc import Callable, Iterator
from typing import Any, TypeVar

from driver.cola.telegram import (
    ALL_KINDS,
    REQUEST_KINDS,
    DeviceTime,
    Dialect,
    RawArgs,
    Telegram,
    fast_new,
)
from driver.cola.values import (
    format_a_float,
    format_a_int,
    format_a_uint,
    parse_a_float,
    parse_a_int,
    parse_a_uint,
)
from driver.errors import DecodeError, LocalProtocolError

_STRUCTS: dict[str, struct.Struct] = {}


def cstruct(fmt: str) -> struct.Struct:
    """A cached compiled big-endian :class:`struct.Struct` for ``fmt`` (without the ``>``)."""
    s = _STRUCTS.get(fmt)
    if s is None:
        s = _STRUCTS[fmt] = struct.Struct(">" + fmt)
    return s


# --- CoLa-A token cursor ---------------------------------------------------------------------


class ACursor:
    """A cursor over CoLa-A argument text: tokens split by single spaces, strings by length."""

    __slots__ = ("data", "end", "pos")

    def __init__(self, data: bytes, pos: int = 0, end: int | None = None) -> None:
        self.data = data
        self.pos = pos
        self.end = len(data) if end is None else end

    def at_end(self) -> bool:
        return self.pos >= self.end

    def token(self) -> bytes:
        """The next space-delimited token (never empty)."""
        pos, end = self.pos, self.end
        if pos >= end:
            raise DecodeError("CoLa-A arguments end too early")
        j = self.data.find(b" ", pos, end)
        if j < 0:
            j = end
            self.pos = end
        else:
            self.pos = j + 1
        if j == pos:
            raise DecodeError(f"empty CoLa-A token at argument offset {pos}")
        return self.data[pos:j]

    def chars(self, n: int) -> bytes:
        """Exactly ``n`` characters (a string body, which may contain spaces)."""
        pos = self.pos
        if n == 0:
            return b""
        stop = pos + n
        if stop > self.end:
            raise DecodeError(f"CoLa-A string of {n} characters runs past the telegram end")
        if stop < self.end:
            if self.data[stop] != 0x20:
                raise DecodeError(f"CoLa-A string of {n} characters not followed by a space")
            self.pos = stop + 1
        else:
            self.pos = stop
        return self.data[pos:stop]

    def tokens_left(self) -> int:
        return 0 if self.pos >= self.end else self.data.count(b" ", self.pos, self.end) + 1


# --- field types -------------------------------------------------------------------------------


class Field:
    """One element of a layout. Subclasses implement the four codec methods and ``describe``."""

    name: str = ""

    def dec_b(self, buf: bytes, pos: int, end: int, out: list[Any]) -> int:
        raise NotImplementedError

    def enc_b(self, it: Iterator[Any], out: list[bytes]) -> None:
        raise NotImplementedError

    def dec_a(self, cur: ACursor, out: list[Any]) -> None:
        raise NotImplementedError

    def enc_a(self, it: Iterator[Any], out: list[str]) -> None:
        raise NotImplementedError

    def describe(self, it: Iterator[Any], out: dict[str, Any]) -> None:
        out[self.name] = _next(it, self.name)


def _next(it: Iterator[Any], what: str) -> Any:
    try:
        return next(it)
    except StopIteration:
        raise LocalProtocolError(f"missing value for {what!r}") from None


def _read_prefix(
    st: struct.Struct, buf: bytes, pos: int, end: int, name: str, where: str
) -> tuple[int, int]:
    """The unsigned prefix ``st`` (a string's length, a block's flag) at ``pos`` of a CoLa-B
    telegram ending at ``end``, and the position after it; ``where`` the prefix stands in the
    error text (``"inside a string length"``)."""
    stop = pos + st.size
    if stop > end:
        raise DecodeError(f"{name}: telegram ends {where}")
    return st.unpack_from(buf, pos)[0], stop


_INT_BITS = {"B": (8, False), "b": (8, True), "H": (16, False), "h": (16, True)}
_INT_BITS |= {"I": (32, False), "i": (32, True)}


class Int(Field):
    """An integer: ``code`` is a struct code (B b H h I i); CoLa-A one hex/decimal token."""

    def __init__(self, name: str, code: str) -> None:
        self.name = name
        self.code = code
        self.st = cstruct(code)
        self.bits, self.signed = _INT_BITS[code]

    def dec_b(self, buf: bytes, pos: int, end: int, out: list[Any]) -> int:
        stop = pos + self.st.size
        if stop > end:
            raise DecodeError(f"{self.name}: telegram ends inside a {self.code} value")
        out.append(self.st.unpack_from(buf, pos)[0])
        return stop

    def enc_b(self, it: Iterator[Any], out: list[bytes]) -> None:
        v = _next(it, self.name)
        if not isinstance(v, int):
            raise LocalProtocolError(f"{self.name}: {v!r} is not an integer")
        try:
            out.append(self.st.pack(v))
        except struct.error as exc:
            raise LocalProtocolError(f"{self.name}: {v!r} does not fit {self.code}") from exc

    def dec_a(self, cur: ACursor, out: list[Any]) -> None:
        parse = parse_a_int if self.signed else parse_a_uint
        out.append(parse(cur.token(), self.bits))

    def enc_a(self, it: Iterator[Any], out: list[str]) -> None:
        v = _next(it, self.name)
        try:
            out.append(format_a_int(v, self.bits) if self.signed else format_a_uint(v, self.bits))
        except LocalProtocolError as exc:
            raise LocalProtocolError(f"{self.name}: {exc}") from None


class Float32(Field):
    """An IEEE-754 float32; CoLa-A 8 hex digits of its bits."""

    _st = cstruct("f")

    def __init__(self, name: str) -> None:
        self.name = name

    def dec_b(self, buf: bytes, pos: int, end: int, out: list[Any]) -> int:
        if pos + 4 > end:
            raise DecodeError(f"{self.name}: telegram ends inside a float32")
        out.append(self._st.unpack_from(buf, pos)[0])
        return pos + 4

    def enc_b(self, it: Iterator[Any], out: list[bytes]) -> None:
        v = _next(it, self.name)
        try:
            out.append(self._st.pack(v))
        except (struct.error, TypeError) as exc:
            raise LocalProtocolError(f"{self.name}: {v!r} is not a float32") from exc

    def dec_a(self, cur: ACursor, out: list[Any]) -> None:
        out.append(parse_a_float(cur.token()))

    def enc_a(self, it: Iterator[Any], out: list[str]) -> None:
        out.append(format_a_float(_next(it, self.name)))


def _check_text(name: str, v: Any, dialect: Dialect, lenbits: int) -> bytes:
    """The latin-1 bytes of the string ``v`` to send in ``dialect`` with a ``lenbits`` length."""
    if not isinstance(v, str):
        raise LocalProtocolError(f"{name}: {v!r} is not a str")
    try:
        raw = v.encode("latin-1")
    except UnicodeEncodeError as exc:
        raise LocalProtocolError(f"{name}: {v!r} is not latin-1") from exc
    if dialect is Dialect.A and any(c < 0x20 or c > 0x7E for c in raw):
        raise LocalProtocolError(f"{name}: {v!r} has characters CoLa-A cannot carry")
    if len(raw) >> lenbits:
        raise LocalProtocolError(f"{name}: string too long ({len(raw)})")
    return raw


class Str(Field):
    """A length-prefixed string (``lenbits`` 16 in variables, 8 in LMDscandata's blocks).

    CoLa-A: a hex length token, a space, then exactly that many characters.
    """

    def __init__(self, name: str, lenbits: int = 16) -> None:
        self.name = name
        self.lst = cstruct("H" if lenbits == 16 else "B")
        self.lenbits = lenbits

    def dec_b(self, buf: bytes, pos: int, end: int, out: list[Any]) -> int:
        n, pos = _read_prefix(self.lst, buf, pos, end, self.name, "inside a string length")
        if pos + n > end:
            raise DecodeError(f"{self.name}: string of {n} bytes runs past the telegram end")
        out.append(buf[pos : pos + n].decode("latin-1"))
        return pos + n

    def enc_b(self, it: Iterator[Any], out: list[bytes]) -> None:
        raw = _check_text(self.name, _next(it, self.name), Dialect.B, self.lenbits)
        out.append(self.lst.pack(len(raw)))
        out.append(raw)

    def dec_a(self, cur: ACursor, out: list[Any]) -> None:
        n = parse_a_uint(cur.token(), self.lenbits)
        out.append(cur.chars(n).decode("latin-1"))

    def enc_a(self, it: Iterator[Any], out: list[str]) -> None:
        v = _next(it, self.name)
        raw = _check_text(self.name, v, Dialect.A, self.lenbits)
        out.append(f"{len(raw):X}")
        if raw:
            out.append(v)


def _dec_b_seq(fields: tuple[Field, ...], buf: bytes, pos: int, end: int, out: list[Any]) -> int:
    for f in fields:
        pos = f.dec_b(buf, pos, end, out)
    return pos


class Repeat(Field):
    """A count (an :class:`Int`) then ``count`` x ``items``; flattened into the values."""

    def __init__(self, count: Int, *items: Field, max_count: int | None = None) -> None:
        self.count = count
        self.items = items
        self.name = count.name
        self.max_count = max_count

    def _check(self, n: int) -> None:
        if self.max_count is not None and n > self.max_count:
            raise DecodeError(f"{self.name}: count {n} above {self.max_count}")

    def dec_b(self, buf: bytes, pos: int, end: int, out: list[Any]) -> int:
        pos = self.count.dec_b(buf, pos, end, out)
        n = out[-1]
        self._check(n)
        for _ in range(n):
            pos = _dec_b_seq(self.items, buf, pos, end, out)
        return pos

    def dec_a(self, cur: ACursor, out: list[Any]) -> None:
        self.count.dec_a(cur, out)
        n = out[-1]
        self._check(n)
        for _ in range(n):
            for f in self.items:
                f.dec_a(cur, out)

    def _encode(self, it: Iterator[Any], out: list[Any], method: str) -> None:
        """The count, then ``n`` x the items, each written by its ``method`` (enc_a or enc_b)."""
        n = _next(it, self.name)
        if not isinstance(n, int) or n < 0:
            raise LocalProtocolError(f"{self.name}: count {n!r} is not a non-negative int")
        if self.max_count is not None and n > self.max_count:
            raise LocalProtocolError(f"{self.name}: count {n} above {self.max_count}")
        getattr(self.count, method)(iter((n,)), out)
        encoders = [getattr(f, method) for f in self.items]
        for _ in range(n):
            for enc in encoders:
                enc(it, out)

    def enc_b(self, it: Iterator[Any], out: list[bytes]) -> None:
        self._encode(it, out, "enc_b")

    def enc_a(self, it: Iterator[Any], out: list[str]) -> None:
        self._encode(it, out, "enc_a")

    def describe(self, it: Iterator[Any], out: dict[str, Any]) -> None:
        n = _next(it, self.name)
        out[self.name] = n
        rows = []
        for _ in range(int(n)):
            row: dict[str, Any] = {}
            for f in self.items:
                f.describe(it, row)
            rows.append(row)
        out[self.name + "_items"] = rows


class Opt(Field):
    """A uint16 flag, then ``items`` when it is 1. One value: ``None`` or the block.

    The block value is the single item's value when there is one item, else a tuple.
    """

    def __init__(self, name: str, *items: Field) -> None:
        self.name = name
        self.flag = cstruct("H")
        self.items = items
        # one item that yields one value -> the value itself; otherwise a tuple
        self.single = len(items) == 1 and not isinstance(items[0], Repeat)

    def _wrap(self, vals: list[Any]) -> Any:
        return vals[0] if self.single else tuple(vals)

    def _present(self, flag: int, out: list[Any]) -> bool:
        """Whether the block follows its ``flag`` (1); for 0 the value ``None`` is out."""
        if flag == 0:
            out.append(None)
        elif flag != 1:
            raise DecodeError(f"{self.name}: flag {flag} is neither 0 nor 1")
        return flag == 1

    def dec_b(self, buf: bytes, pos: int, end: int, out: list[Any]) -> int:
        flag, pos = _read_prefix(self.flag, buf, pos, end, self.name, "before its flag")
        if not self._present(flag, out):
            return pos
        vals: list[Any] = []
        pos = _dec_b_seq(self.items, buf, pos, end, vals)
        out.append(self._wrap(vals))
        return pos

    def dec_a(self, cur: ACursor, out: list[Any]) -> None:
        if not self._present(parse_a_uint(cur.token(), self.flag.size * 8), out):
            return
        vals: list[Any] = []
        for f in self.items:
            f.dec_a(cur, vals)
        out.append(self._wrap(vals))

    def _encode(self, it: Iterator[Any], out: list[Any], method: str, flags: tuple) -> None:
        """The flag (``flags[0]`` for no block, ``flags[1]``), then the block's items, each
        written by its ``method`` (enc_a or enc_b)."""
        v = _next(it, self.name)
        out.append(flags[v is not None])
        if v is None:
            return
        if not self.single and not isinstance(v, tuple):
            raise LocalProtocolError(f"{self.name}: block {v!r} is not a tuple")
        inner = iter((v,) if self.single else v)
        for f in self.items:
            getattr(f, method)(inner, out)
        _check_done(inner, self.name)

    def enc_b(self, it: Iterator[Any], out: list[bytes]) -> None:
        self._encode(it, out, "enc_b", (self.flag.pack(0), self.flag.pack(1)))

    def enc_a(self, it: Iterator[Any], out: list[str]) -> None:
        self._encode(it, out, "enc_a", ("0", "1"))

    def describe(self, it: Iterator[Any], out: dict[str, Any]) -> None:
        v = _next(it, self.name)
        if v is None or self.single:
            if isinstance(v, DeviceTime):
                v = v.isoformat()
            out[self.name] = v
            return
        row: dict[str, Any] = {}
        inner = iter(v)
        for f in self.items:
            f.describe(inner, row)
        out[self.name] = row


def _check_done(it: Iterator[Any], what: str) -> None:
    extra = next(it, _SENTINEL)
    if extra is not _SENTINEL:
        raise LocalProtocolError(f"{what}: too many values (first extra {extra!r})")


_SENTINEL = object()


class Time(Field):
    """The 11-byte time block: uint16 year, uint8 month day hour minute second, uint32 us."""

    _st = cstruct("HBBBBBI")
    _names = ("year", "month", "day", "hour", "minute", "second", "microsecond")
    _fields = tuple(Int(name, code) for name, code in zip(_names, "HBBBBBI", strict=True))

    def __init__(self, name: str = "time") -> None:
        self.name = name

    def dec_b(self, buf: bytes, pos: int, end: int, out: list[Any]) -> int:
        if pos + 11 > end:
            raise DecodeError(f"{self.name}: telegram ends inside the time block")
        out.append(DeviceTime(*self._st.unpack_from(buf, pos)))
        return pos + 11

    def dec_a(self, cur: ACursor, out: list[Any]) -> None:
        vals: list[Any] = []
        for f in self._fields:
            f.dec_a(cur, vals)
        out.append(DeviceTime(*vals))

    def _vals(self, it: Iterator[Any]) -> tuple[int, ...]:
        v = _next(it, self.name)
        if not isinstance(v, DeviceTime):
            raise LocalProtocolError(f"{self.name}: {v!r} is not a DeviceTime")
        return (v.year, v.month, v.day, v.hour, v.minute, v.second, v.microsecond)

    def enc_b(self, it: Iterator[Any], out: list[bytes]) -> None:
        try:
            out.append(self._st.pack(*self._vals(it)))
        except struct.error as exc:
            raise LocalProtocolError(f"{self.name}: {exc}") from exc

    def enc_a(self, it: Iterator[Any], out: list[str]) -> None:
        inner = iter(self._vals(it))
        for f in self._fields:
            f.enc_a(inner, out)

    def describe(self, it: Iterator[Any], out: dict[str, Any]) -> None:
        v = _next(it, self.name)
        out[self.name] = v.isoformat() if isinstance(v, DeviceTime) else v


class OutputStates(Field):
    """LIDoutputstate's list of (uint8 state, uint32 switch count); its length is implied by
    the telegram length (the trailer is a uint16 time flag and, when set, an 11-byte time block).
    One value: a tuple of ``(state, count)`` pairs."""

    _pair = cstruct("BI")

    def __init__(self, name: str = "outputs") -> None:
        self.name = name

    def dec_b(self, buf: bytes, pos: int, end: int, out: list[Any]) -> int:
        rest = end - pos
        if (rest - 2) % 5 == 0 and rest >= 2 and buf[end - 2 : end] == b"\x00\x00":
            n = (rest - 2) // 5
        elif (rest - 13) % 5 == 0 and rest >= 13 and buf[end - 13 : end - 11] == b"\x00\x01":
            n = (rest - 13) // 5
        else:
            raise DecodeError(f"{self.name}: {rest} bytes do not form output states + trailer")
        st = self._pair
        out.append(tuple(st.unpack_from(buf, pos + 5 * k) for k in range(n)))
        return pos + 5 * n

    def dec_a(self, cur: ACursor, out: list[Any]) -> None:
        left = cur.tokens_left()
        n = (left - 1) // 2 if (left - 1) % 2 == 0 else (left - 8) // 2
        if n < 0:
            raise DecodeError(f"{self.name}: {left} tokens do not form output states + trailer")
        pairs = ((parse_a_uint(cur.token(), 8), parse_a_uint(cur.token(), 32)) for _ in range(n))
        out.append(tuple(pairs))

    def _pairs(self, it: Iterator[Any]) -> tuple[tuple[int, int], ...]:
        v = _next(it, self.name)
        if not isinstance(v, tuple | list) or not all(
            isinstance(p, tuple | list) and len(p) == 2 for p in v
        ):
            raise LocalProtocolError(f"{self.name}: {v!r} is not a sequence of (state, count)")
        return tuple((p[0], p[1]) for p in v)

    def enc_b(self, it: Iterator[Any], out: list[bytes]) -> None:
        try:
            out.extend(self._pair.pack(s, c) for s, c in self._pairs(it))
        except struct.error as exc:
            raise LocalProtocolError(f"{self.name}: {exc}") from exc

    def enc_a(self, it: Iterator[Any], out: list[str]) -> None:
        for s, c in self._pairs(it):
            out.append(format_a_uint(s, 8))
            out.append(format_a_uint(c, 32))

    def describe(self, it: Iterator[Any], out: dict[str, Any]) -> None:
        out[self.name] = [list(p) for p in _next(it, self.name)]


# --- layouts ----------------------------------------------------------------------------------


#: what :meth:`Layout._write` fills: the parts of an encoding, or the values by field name
_Out = TypeVar("_Out", list[Any], dict[str, Any])


class Layout:
    """A sequence of fields, decoded from and encoded to either dialect."""

    #: for a layout of one custom field: ``f(buf, pos, end) -> value`` decoding all of it
    #: (CoLa-B), skipping the generic field loop on the hot path (LMDscandata)
    whole_b: Callable[[bytes, int, int], Any] | None = None
    #: the same for CoLa-A: ``f(data, pos, end) -> value`` from all the argument text
    whole_a: Callable[[bytes, int, int], Any] | None = None

    def __init__(self, *fields: Field) -> None:
        self.fields = fields

    def decode_b(self, buf: bytes, pos: int, end: int) -> tuple[Any, ...]:
        out: list[Any] = []
        for f in self.fields:
            pos = f.dec_b(buf, pos, end, out)
        if pos != end:
            raise DecodeError(f"{end - pos} argument bytes left over")
        return tuple(out)

    def decode_a(self, data: bytes, pos: int = 0, end: int | None = None) -> tuple[Any, ...]:
        cur = ACursor(data, pos, end)
        out: list[Any] = []
        for f in self.fields:
            f.dec_a(cur, out)
        if not cur.at_end():
            raise DecodeError(f"{cur.tokens_left()} CoLa-A argument tokens left over")
        return tuple(out)

    def _write(self, args: tuple[Any, ...], method: str, out: _Out) -> _Out:
        """Every field's ``method`` (enc_a, enc_b or describe) over ``args`` into ``out``."""
        it = iter(args)
        for f in self.fields:
            getattr(f, method)(it, out)
        _check_done(it, "arguments")
        return out

    def encode_b(self, args: tuple[Any, ...]) -> bytes:
        return b"".join(self._write(args, "enc_b", []))

    def encode_a(self, args: tuple[Any, ...]) -> bytes:
        return " ".join(self._write(args, "enc_a", [])).encode("latin-1")

    def describe(self, args: tuple[Any, ...]) -> dict[str, Any]:
        """The values by field name (for ``scanseg decode``)."""
        return self._write(args, "describe", {})


class Choice(Layout):
    """The first of several layouts that decodes the whole argument (``fieldNNN``)."""

    def __init__(self, *alternatives: Layout) -> None:
        self.alternatives = alternatives
        self.fields = ()

    def _first(self, fn: Callable[[Layout], Any]) -> Any:
        errors = []
        for alt in self.alternatives:
            try:
                return fn(alt)
            except (DecodeError, LocalProtocolError) as exc:
                errors.append(exc)
        raise type(errors[-1])("; ".join(str(e) for e in errors))

    def decode_b(self, buf: bytes, pos: int, end: int) -> tuple[Any, ...]:
        return self._first(lambda alt: alt.decode_b(buf, pos, end))

    def decode_a(self, data: bytes, pos: int = 0, end: int | None = None) -> tuple[Any, ...]:
        return self._first(lambda alt: alt.decode_a(data, pos, end))

    def encode_b(self, args: tuple[Any, ...]) -> bytes:
        return self._first(lambda alt: alt.encode_b(args))

    def encode_a(self, args: tuple[Any, ...]) -> bytes:
        return self._first(lambda alt: alt.encode_a(args))

    def describe(self, args: tuple[Any, ...]) -> dict[str, Any]:
        return self._first(lambda alt: alt.describe(args))


#: ``U8("status")`` is ``Int("status", "B")``; likewise for the other widths
U8 = functools.partial(Int, code="B")
U16 = functools.partial(Int, code="H")
U32 = functools.partial(Int, code="I")
I16 = functools.partial(Int, code="h")
I32 = functools.partial(Int, code="i")


EMPTY = Layout()
STATUS_U8 = Layout(U8("status"))
FLAG_U8 = Layout(U8("on"))


def _sectors() -> Repeat:
    return Repeat(
        U16("sectors"), U32("resolution"), I32("start_angle"), I32("stop_angle"), max_count=16
    )


SCAN_CONFIG = Layout(U32("frequency"), _sectors())
OUTPUT_RANGE = Layout(_sectors())
SCAN_DATA_CONFIG = Layout(
    U8("output_channel"),
    U8("output_channel_hi"),
    U8("remission"),
    U8("resolution"),
    U8("unit"),
    U8("encoder"),
    U8("encoder_hi"),
    U8("position"),
    U8("device_name"),
    U8("comment"),
    U8("time"),
    U16("output_interval"),
)
FIELD_CONFIG = Choice(
    Layout(U8("empty")),
    Layout(
        Float32("distance_scale"),
        Float32("distance_offset"),
        U32("angle_step"),
        I32("angle_offset"),
        U8("field_type"),
        U8("field_number"),
        Opt(
            "segmented",
            Repeat(U16("points"), U16("beam"), U16("start_distance"), U16("stop_distance")),
        ),
        Opt(
            "rectangle",
            I32("ref_angle"),
            U16("ref_distance"),
            I32("rotation"),
            U32("width"),
            U32("length"),
        ),
        Opt("radial"),
        Opt(
            "dynamic",
            I32("ref_angle"),
            U16("ref_distance"),
            I32("rotation"),
            U32("width"),
            U32("length"),
            I16("max_speed"),
            U32("max_length"),
        ),
        Repeat(U16("names"), Str("field_name")),
        U16("trailer"),
    ),
)
INPUT_STATE = Layout(
    U16("version"),
    U32("system_counter"),
    U8("input1"),
    U8("input2"),
    U8("input3"),
    U8("input4"),
    Opt("time", Time()),
)
OUTPUT_STATE = Layout(U16("version"), U32("system_counter"), OutputStates(), Opt("time", Time()))

#: (kind, name) -> layout. ``sRN <anything>`` and ``sWA <anything>`` carry nothing; ``sEN`` and
#: ``sEA`` carry a uint8 on/off flag (see :func:`layout_for`).
LAYOUTS: dict[tuple[str, str], Layout] = {
    ("sMN", "SetAccessMode"): Layout(U8("level"), U32("password_hash")),
    ("sAN", "SetAccessMode"): Layout(U8("accepted")),
    ("sMN", "Run"): EMPTY,
    ("sAN", "Run"): Layout(U8("success")),
    ("sWN", "EIHstCola"): Layout(U8("cola_b")),
    ("sRA", "EIHstCola"): Layout(U8("cola_b")),
    ("sRA", "FirmwareVersion"): Layout(Str("version")),
    ("sRA", "DeviceIdent"): Layout(Str("name"), Str("version")),
    ("sRA", "SerialNumber"): Layout(Str("serial_number")),
    ("sRA", "DItype"): Layout(Str("device_type")),
    ("sRA", "OrdNum"): Layout(Str("order_number")),
    ("sRA", "SCdevicestate"): Layout(U8("state")),
    ("sRA", "ODoprh"): Layout(U32("operating_hours_0_1h")),
    ("sRA", "ODpwrc"): Layout(U32("power_on_count")),
    ("sRA", "LocationName"): Layout(Str("location")),
    ("sWN", "LocationName"): Layout(Str("location")),
    ("sRA", "LMPoutputRange"): OUTPUT_RANGE,
    ("sWN", "LMPoutputRange"): OUTPUT_RANGE,
    ("sRA", "LMPscancfg"): SCAN_CONFIG,
    ("sMN", "mLMPsetscancfg"): SCAN_CONFIG,
    ("sAN", "mLMPsetscancfg"): Layout(U8("status"), U32("frequency"), _sectors()),
    ("sRA", "LMDscandatacfg"): SCAN_DATA_CONFIG,
    ("sWN", "LMDscandatacfg"): SCAN_DATA_CONFIG,
    ("sMN", "LMCstartmeas"): EMPTY,
    ("sAN", "LMCstartmeas"): STATUS_U8,
    ("sMN", "LMCstopmeas"): EMPTY,
    ("sAN", "LMCstopmeas"): STATUS_U8,
    ("sMN", "LMCstandby"): EMPTY,
    ("sAN", "LMCstandby"): STATUS_U8,
    ("sMN", "mEEwriteall"): EMPTY,
    ("sAN", "mEEwriteall"): Layout(U8("success")),
    ("sRA", "STlms"): Layout(
        U16("status"),
        U8("temperature_flag"),
        Str("time"),
        Str("date"),
        U32("reserved1"),
        U32("reserved2"),
        U32("reserved3"),
    ),
    ("sRA", "LIDinputstate"): INPUT_STATE,
    ("sSN", "LIDinputstate"): INPUT_STATE,
    ("sSN", "LIDoutputstate"): OUTPUT_STATE,
    ("sRA", "LIDoutputstate"): OUTPUT_STATE,
}

_FIELD_NAME = re.compile(r"field\d{3}\Z")


def register(kind: str, name: str, layout: Layout) -> None:
    """Add or replace a layout (the LMDscandata codec registers itself this way)."""
    if kind not in ALL_KINDS:
        raise ValueError(f"unknown kind {kind!r}")
    LAYOUTS[(kind, name)] = layout
    _HEAD_CACHE.clear()


def layout_for(kind: str, name: str) -> tuple[Layout | None, bool]:
    """The layout for ``(kind, name)`` and whether it is exact (strict) or a by-kind default.

    A by-kind default that does not fit leaves the arguments raw instead of failing.
    """
    lay = LAYOUTS.get((kind, name))
    if lay is not None:
        return lay, True
    if kind == "sRA" and _FIELD_NAME.match(name):
        return FIELD_CONFIG, True
    if kind == "sRN" or kind == "sWA":
        return EMPTY, False
    if kind == "sEN" or kind == "sEA":
        return FLAG_U8, False
    return None, False


# --- telegram payloads --------------------------------------------------------------------------


_HEAD_CACHE: dict[bytes, tuple[str, str, Layout | None, bool]] = {}


def _head(head: bytes) -> tuple[str, str, Layout | None, bool]:
    """``b"sSN LMDscandata"`` -> (kind, name, layout, strict), cached."""
    hit = _HEAD_CACHE.get(head)
    if hit is None:
        kind = head[:3].decode("latin-1")
        if kind not in ALL_KINDS:
            raise DecodeError(f"unknown telegram kind {kind!r}")
        if len(head) < 5 or head[3] != 0x20:
            raise DecodeError(f"telegram {head[:40]!r} lacks '<kind> <name>'")
        name = head[4:].decode("latin-1")
        lay, strict = layout_for(kind, name)
        hit = (kind, name, lay, strict)
        if len(_HEAD_CACHE) < 4096:
            _HEAD_CACHE[head] = hit
    return hit


def _raw(kind: str, name: str, payload: bytes, argpos: int, dialect: Dialect) -> Telegram:
    rest = payload[argpos:]
    return Telegram(kind, name, (RawArgs(dialect, rest),) if rest else (), dialect)


def decode_payload(payload: bytes, dialect: Dialect) -> Telegram:
    """A telegram from its payload (CoLa-B: the LEN bytes; CoLa-A: between STX and ETX)."""
    n = len(payload)
    if payload[:3] == b"sFA":
        if dialect is Dialect.B:
            if n != 5:
                raise DecodeError(f"CoLa-B sFA payload of {n} bytes (need 5)")
            return Telegram("sFA", "", (int.from_bytes(payload[3:5], "big"),), Dialect.B)
        if n < 5 or payload[3] != 0x20:
            raise DecodeError(f"bad CoLa-A sFA {payload[:40]!r}")
        return Telegram("sFA", "", (parse_a_uint(payload[4:], 16),), Dialect.A)
    j = payload.find(b" ", 4)
    if j < 0:
        kind, name, lay, strict = _head(payload)
        argpos = n
    else:
        kind, name, lay, strict = _head(payload[:j])
        argpos = j + 1
    if lay is None:
        return _raw(kind, name, payload, argpos, dialect)
    try:
        if dialect is Dialect.B:
            fast = lay.whole_b
            args = (
                (fast(payload, argpos, n),)
                if fast is not None
                else lay.decode_b(payload, argpos, n)
            )
        else:
            fast = lay.whole_a
            args = (
                (fast(payload, argpos, n),)
                if fast is not None
                else lay.decode_a(payload, argpos, n)
            )
    except (struct.error, ValueError, IndexError) as exc:  # DecodeError is a ValueError
        if strict:
            raise DecodeError(f"{kind} {name}: {exc}") from None
        return _raw(kind, name, payload, argpos, dialect)
    return fast_new(Telegram, {"kind": kind, "name": name, "args": args, "dialect": dialect})


def encode_args(telegram: Telegram, dialect: Dialect) -> bytes:
    """The argument bytes of ``telegram`` in ``dialect`` (after ``"<kind> <name> "``)."""
    kind, args = telegram.kind, telegram.args
    if kind == "sFA":
        if len(args) != 1 or not isinstance(args[0], int) or not 0 <= args[0] <= 0xFFFF:
            raise LocalProtocolError(f"sFA needs one uint16 code, got {args!r}")
        return args[0].to_bytes(2, "big") if dialect is Dialect.B else f"{args[0]:X}".encode()
    if len(args) == 1 and isinstance(args[0], RawArgs):
        raw = args[0]
        if raw.dialect is not dialect:
            raise LocalProtocolError(
                f"{telegram.command}: raw CoLa-{raw.dialect.value} arguments cannot be sent "
                f"as CoLa-{dialect.value}"
            )
        return raw.data
    lay, _strict = layout_for(kind, telegram.name)
    if lay is None:
        if args:
            raise LocalProtocolError(
                f"{telegram.command}: no layout known; pass the arguments as RawArgs"
            )
        return b""
    return lay.encode_b(args) if dialect is Dialect.B else lay.encode_a(args)


def encode_payload(telegram: Telegram, dialect: Dialect) -> bytes:
    """The full payload: ``"<kind> <name>"`` + separator + arguments, per 1.1 / 1.2."""
    kind = telegram.kind
    if kind not in ALL_KINDS:
        raise LocalProtocolError(f"unknown telegram kind {kind!r}")
    argb = encode_args(telegram, dialect)
    if kind == "sFA":
        return b"sFA" + argb if dialect is Dialect.B else b"sFA " + argb
    name = telegram.name
    if not name or " " in name:
        raise LocalProtocolError(f"bad telegram name {name!r}")
    head = f"{kind} {name}".encode("latin-1")
    if dialect is Dialect.B:
        if not argb and kind in REQUEST_KINDS:
            return head
        return head + b" " + argb
    if not argb:
        return head
    if any(c < 0x20 or c > 0x7E for c in argb):
        raise LocalProtocolError(f"{telegram.command}: CoLa-A arguments must be printable ASCII")
    return head + b" " + argb


def describe_args(telegram: Telegram) -> dict[str, Any] | None:
    """The arguments by field name, or ``None`` when the layout is unknown (raw)."""
    if telegram.kind == "sFA" or telegram.raw is not None:
        return None
    lay, _ = layout_for(telegram.kind, telegram.name)
    if lay is None:
        return None
    try:
        return lay.describe(telegram.args)
    except (LocalProtocolError, TypeError, StopIteration):
        return None
