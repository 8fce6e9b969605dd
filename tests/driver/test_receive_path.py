"""The fast receive paths agree with the careful ones: CoLa-A through CoLa-B, range tables."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from driver.cola import (
    Channel,
    Dialect,
    ScanData,
    answer,
    encode_scan_a,
    encode_telegram,
    scan_equal,
)
from driver.cola.scandata import _scan_a_careful, _scan_a_fast, decode_scan_a
from driver.errors import DecodeError
from driver.lms100 import _Converter
from harness.bench.decode import synthetic_scan


def _args_a(scan: ScanData) -> bytes:
    """The CoLa-A argument text of ``scan`` (after ``sSN LMDscandata ``)."""
    fr = encode_telegram(answer("sSN", "LMDscandata", scan), Dialect.A)[1:-1]
    return fr[len(b"sSN LMDscandata ") :]


def _rssi(bits: int) -> Channel:
    rng = np.random.default_rng(3)
    dtype = np.uint16 if bits == 16 else np.uint8
    vals = rng.integers(0, 1 << bits, 541).astype(dtype)
    vals.setflags(write=False)
    return Channel("RSSI1", 1.0, 0.0, -450000, 5000, vals, bits)


BASE = synthetic_scan()
USUAL = [
    BASE,
    BASE.replace(timestamp=None),
    BASE.replace(channels8=(_rssi(8),)),
    BASE.replace(channels16=(*BASE.channels16, _rssi(16))),
    BASE.replace(encoders=((5, -3), (70000, 12))),
    BASE.replace(channels16=()),
    BASE.replace(
        channels16=(Channel("DIST1", 1.0, 0.0, 0, 5000, np.array([0, 1, 0xF, 0x10, 0xFFFF]), 16),)
    ),
    BASE.replace(position=(1.0, 2.0, 3.0, 0.5, 0.25, 0.125, 1)),
    BASE.replace(device_name="front"),
    BASE.replace(comment="x y"),
    BASE.replace(comment="", device_name="a"),
    BASE.replace(event=("ABCD", 1, 2, -3)),
    BASE.replace(timestamp=None, event=("ABCD", 0xFFFFFFFF, 0, 7)),
]


@pytest.mark.parametrize("scan", USUAL, ids=range(len(USUAL)))
def test_usual_telegrams_take_the_fast_path(scan: ScanData) -> None:
    args = _args_a(scan)
    fast = _scan_a_fast(args, 0, len(args))
    assert fast is not None
    assert scan_equal(fast, scan)
    assert scan_equal(fast, _scan_a_careful(args, 0, len(args)))
    for c in fast.channels:
        assert not c.values.flags.writeable
        assert c.values.dtype == (np.uint16 if c.bits == 16 else np.uint8)


def _variants() -> list[bytes]:
    """Edge cases around the values: odd tokens, empty tokens, wrong widths, other blocks."""
    args = _args_a(BASE)
    toks = args.split(b" ")
    first = toks.index(b"DIST1") + 6
    out = []
    for new in (
        b"0005AD",  # leading zeros: the careful path accepts them
        b"00000000000000001",
        b"10000",  # too wide for uint16
        b"100000000",
        b"fff",  # lowercase hex
        b"+5",  # decimal
        b"-1",
        b"0x1F",
        b"1_0",
        b"G",
        b"",  # an empty token
    ):
        for j in (first, first + 1, first + 540, 0, 5, len(toks) - 1, len(toks) - 3):
            t = list(toks)
            t[j] = new
            out.append(b" ".join(t))
    out += [args + b" ", b" " + args, args.replace(b" ", b"  ", 1), args[:-2], args + b" 0"]
    # the channel head and the tail: names not of 5 characters, floats not of 8 digits, time
    # values wider than their field, flags other than 0 / 1
    for j, new in (
        (first - 6, b"DIST"),
        (first - 6, b"DIST12"),
        (first - 5, b"3F80000"),
        (first - 4, b"000000000"),
        (len(toks) - 7, b"100"),
        (len(toks) - 9, b"2"),
        (len(toks) - 11, b"1"),
    ):
        t = list(toks)
        t[j] = new
        out.append(b" ".join(t))
    out.append(b" ".join(toks[:first] + [b"1"] * 541 + toks[first + 541 :]))
    rssi = _args_a(BASE.replace(channels8=(_rssi(8),)))
    t8 = rssi.split(b" ")
    r = t8.index(b"RSSI1") + 6
    for new in (b"1FF", b"0FF", b"100", b"ff", b"000", b"7"):
        t = list(t8)
        t[r + 3] = new
        out.append(b" ".join(t))
    for other in (BASE.replace(device_name="front"), BASE.replace(comment="x y")):
        a = _args_a(other)
        out += [a.replace(b" 5 front", b" 6 front"), a.replace(b"3 x y", b"4 x y"), a[:-12]]
    # an event type not of 4 characters (the compiled pass stops there, reads nothing before)
    a = _args_a(BASE.replace(event=("ABCD", 1, 2, -3)))
    out += [a.replace(b" ABCD ", b" ABCDE "), a.replace(b" ABCD ", b" ABC ")]
    return out


def _outcome(fn, args: bytes):
    try:
        return fn(args, 0, len(args))
    except DecodeError as exc:
        return exc


@pytest.mark.parametrize("args", _variants())
def test_fast_path_agrees_with_the_careful_path(args: bytes) -> None:
    careful = _outcome(_scan_a_careful, args)
    fast = _scan_a_fast(args, 0, len(args))
    if fast is not None:
        assert isinstance(careful, ScanData), careful
        assert scan_equal(fast, careful)
    got = _outcome(decode_scan_a, args)
    if isinstance(careful, ScanData):
        assert isinstance(got, ScanData) and scan_equal(got, careful)
    else:
        assert type(got) is type(careful) and str(got) == str(careful)


def _per_beam(raw: np.ndarray, scale: float, offset: float) -> np.ndarray:
    """The ranges arithmetic the table stands for (uint16 * float32, + float32, NaN at 0)."""
    r = raw * np.float32(scale * 0.001)
    if offset:
        r += np.float32(offset)
    r[raw == 0] = np.nan
    return r


@pytest.mark.parametrize(
    ("scale", "offset"),
    [(1.0, 0.0), (2.0, 1.5), (0.1, -3.0), (-0.0, 0.0), (0.0, 0.0), (1e30, 0.0), (3.3, 1e20)],
)
def test_converter_ranges_bit_identical_to_the_arithmetic(scale: float, offset: float) -> None:
    raw = np.array([0, 1, 2, 50, 1000, 20000, 65535] * 20, np.uint16)
    raw.setflags(write=False)
    data = BASE.replace(channels16=(Channel("DIST1", scale, offset, -450000, 5000, raw, 16),))
    conv = _Converter(0.5)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # 1e30 overflows float32 (inf)
        want = _per_beam(raw, scale, offset)
        for _ in range(2):  # built, then from the cache
            scan = conv.convert(data, stamp=1.0, scan_time=1.0, clock_scale=1.0, seq=0)
        assert scan.ranges.dtype == np.float32 and not scan.ranges.flags.writeable
        assert scan.ranges.tobytes() == want.astype(np.float32).tobytes()
        # the ranges the compiled CoLa-A pass made on the way (from the factors as sent,
        # float32) are those of the arithmetic, bit for bit
        a = encode_scan_a(data)
        decoded = _scan_a_fast(a, 0, len(a))
        assert decoded is not None and decoded.channels16[0].metres is not None
        sent = decoded.channels16[0]
        want = _per_beam(raw, sent.scale, sent.offset)
        scan = conv.convert(decoded, stamp=1.0, scan_time=1.0, clock_scale=1.0, seq=0)
        assert scan.ranges is sent.metres and not scan.ranges.flags.writeable
        assert scan.ranges.tobytes() == want.astype(np.float32).tobytes()


def test_converter_table_is_keyed_by_bits_and_intensities_exact() -> None:
    raw = np.array([0, 7, 300], np.uint16)
    conv = _Converter(0.5)
    outs = []
    for scale in (0.0, -0.0, 0.0):
        ch = Channel("DIST1", scale, 0.0, -450000, 5000, raw, 16)
        outs.append(
            conv.convert(
                BASE.replace(channels16=(ch,)), stamp=1.0, scan_time=1.0, clock_scale=1.0, seq=0
            ).ranges
        )
    assert np.signbit(outs[1][1:]).all() and not np.signbit(outs[0][1:]).any()
    assert outs[0].tobytes() == outs[2].tobytes()
    for bits in (8, 16):
        rssi = _rssi(bits)
        data = (
            BASE.replace(channels8=(rssi,))
            if bits == 8
            else BASE.replace(channels16=(*BASE.channels16, rssi))
        )
        scan = _Converter(1.0).convert(data, stamp=1.0, scan_time=1.0, clock_scale=1.0, seq=0)
        assert scan.intensities is not None and not scan.intensities.flags.writeable
        want = rssi.values[::2].astype(np.float32)
        assert scan.intensities.tobytes() == want.tobytes()


def test_converter_shares_one_read_only_angles_array_per_geometry() -> None:
    from driver.scan import Scan

    conv = _Converter(0.5)
    a = conv.convert(BASE, stamp=1.0, scan_time=1.0, clock_scale=1.0, seq=0)
    b = conv.convert(BASE, stamp=2.0, scan_time=2.0, clock_scale=1.0, seq=1)
    assert a.angles is b.angles and not a.angles.flags.writeable
    fresh = Scan(**{f: getattr(a, f) for f in ("ranges", "angle_min", "angle_increment")}
                 | {k: getattr(a, k) for k in ("stamp", "scan_time", "time_increment",
                                                "scan_period", "device_time_us", "scan_counter",
                                                "telegram_counter")})  # fmt: skip
    assert fresh.angles.tobytes() == a.angles.tobytes()  # the same floats as Scan computes
    c = _Converter(1.0).convert(BASE, stamp=3.0, scan_time=3.0, clock_scale=1.0, seq=2)
    assert c.angles.shape[0] == c.n_beams and c.angles is not a.angles
