"""LMDscandata: decode/encode in both dialects, byte-exact on real captures, property tests."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from driver.cola import (
    Channel,
    ColaConnection,
    DeviceTime,
    Dialect,
    Role,
    ScanData,
    Telegram,
    answer,
    decode_payload,
    decode_scan_a,
    decode_scan_b,
    encode_scan_a,
    encode_scan_b,
    encode_telegram,
    example_scan,
    scan_equal,
)
from driver.cola.scandata import _scan_a_fast
from driver.errors import DecodeError, LocalProtocolError

DATA = Path(__file__).resolve().parents[1] / "data"


def scan_frames(path: Path) -> list[bytes]:
    out = []
    for e in json.loads(path.read_text()):
        fr = bytes.fromhex(e["_source"]["layers"]["tcp"]["tcp.payload"].replace(":", ""))
        if fr[8:24] == b"sSN LMDscandata ":
            out.append(fr)
    return out


CAPTURES = {
    p.name: scan_frames(p)
    for p in sorted(DATA.glob("*.json"))
    if "rms" not in p.name  # the radar capture has no LMDscandata
}


def ro(a):
    a = np.asarray(a)
    a.setflags(write=False)
    return a


def lms111_scan(values=None, **changes) -> ScanData:
    """The first scan of LMS111-2021 (cola-lms1xx.md 4.1), with made-up middle ranges."""
    if values is None:
        values = np.full(541, 100, np.uint16)
        values[:5] = [93, 80, 86, 89, 82]
        values[-4:] = [91, 90, 80, 77]
    s = example_scan(ro(values))
    return s.replace(**changes) if changes else s


def test_annotated_lms111_scan_layout():
    frame = encode_telegram(answer("sSN", "LMDscandata", lms111_scan()), Dialect.B)
    assert len(frame) == 1191
    head = bytes.fromhex(
        "02020202 0000049e 73534e204c4d447363616e6461746120 0001 0001 0114097a 0100 f768 0004"
        "74287d59 74288993 0000 0100 0000 00001388 00000168 0000 0001 4449535431 3f800000"
        "00000000 fff92230 1388 021d 005d 0050 0056 0059 0052"
    )
    assert frame[:95] == head
    tail = bytes.fromhex(
        "005b 005a 0050 004d 0000 0000 0000 0000 0001 07b2 01 01 02 37 22 000d90a8 0000"
    )
    assert frame[1159:1190] == tail
    t = decode_payload(frame[8:-1], Dialect.B)
    assert scan_equal(t.args[0], lms111_scan())


def test_annotated_scan_cola_a_rendering():
    a = encode_scan_a(lms111_scan()).decode()
    assert a.startswith(
        "1 1 114097A 1 0 F768 4 74287D59 74288993 0 0 1 0 0 1388 168 0 1 DIST1 3F800000 "
        "00000000 FFF92230 1388 21D 5D 50 56 59 52 "
    )
    assert a.endswith(" 5B 5A 50 4D 0 0 0 0 1 7B2 1 1 2 37 22 D90A8 0")


def test_quoted_lms111_cola_a_poll_answer():
    # the real quoted LMS111 text (section 4.1), middle values filled in
    mid = " ".join(["7E", "82", "7D"] + ["64"] * 537 + ["67"])
    text = (
        "sRA LMDscandata 1 1 8D4C04 0 0 45FF 37 280F6 28A73 0 0 7 0 0 1388 168 0 1 DIST1 "
        f"3F800000 00000000 FFF92230 1388 21D {mid} 0 0 1 7 Derecha 0 1 7B2 1 1 0 2A 27 28870 0"
    ).encode()
    conn = ColaConnection(Role.CLIENT)
    conn.receive_data(b"\x02" + text + b"\x03")
    (t,) = list(conn.events())
    s = t.args[0]
    assert (s.serial_number, s.telegram_counter, s.scan_counter) == (0x8D4C04, 0x45FF, 0x37)
    assert s.outputs == (7, 0) and s.device_name == "Derecha" and s.comment is None
    assert s.timestamp == DeviceTime(1970, 1, 1, 0, 42, 39, 0x28870)
    d = s.channel("DIST1")
    assert d.values.shape == (541,) and d.values[:3].tolist() == [126, 130, 125]
    assert d.values[-1] == 0x67 and d.values.dtype == np.uint16 and not d.values.flags.writeable
    assert encode_telegram(t, Dialect.A) == b"\x02" + text + b"\x03"
    assert scan_equal(_scan_a_fast(text, 16, len(text)), s)  # the compiled pass, name block too
    # and the same scan from CoLa-B
    b = encode_telegram(t, Dialect.B)
    t2 = decode_payload(b[8:-1], Dialect.B)
    assert scan_equal(t2.args[0], s)


@pytest.mark.parametrize("name", sorted(CAPTURES))
def test_every_captured_scan_round_trips_both_dialects(name):
    frames = CAPTURES[name]
    assert frames
    for fr in frames:
        t = decode_payload(fr[8:-1], Dialect.B)
        s = t.args[0]
        assert isinstance(s, ScanData)
        assert encode_telegram(t, Dialect.B) == fr
        a = encode_telegram(t, Dialect.A)
        ta = decode_payload(a[1:-1], Dialect.A)
        assert scan_equal(ta.args[0], s)
        assert scan_equal(_scan_a_fast(a, a.index(b" ", 5) + 1, len(a) - 1), s)
        assert encode_telegram(ta, Dialect.A) == a
        assert encode_telegram(ta, Dialect.B) == fr


def test_captured_scan_contents():
    lms511 = decode_payload(
        CAPTURES["sick_scan_xd__20210302_lms511.pcapng.json"][0][8:-1], Dialect.B
    )
    s = lms511.args[0]
    assert s.serial_number == 18110550 and s.scan_frequency == 2500
    d, r = s.channel("DIST1"), s.channel("RSSI1")
    assert (d.bits, r.bits, d.values.shape, r.values.dtype) == (16, 8, (1141,), np.uint8)
    assert (d.start_angle, d.step) == (-50000, 1667)
    assert s.channel("DIST2") is None
    mrs = decode_payload(CAPTURES["sick_scan_xd__mrs1xxx_test01_tcp_data.json"][0][8:-1], Dialect.B)
    m = mrs.args[0]
    assert [c.name for c in m.channels16] == ["DIST1", "DIST2", "DIST3"]
    assert [c.name for c in m.channels8] == ["RSSI1", "RSSI2", "RSSI3"]
    layer = {
        decode_payload(f[8:-1], Dialect.B).args[0].reserved
        for f in CAPTURES["sick_scan_xd__mrs1xxx_test01_tcp_data.json"]
    }
    assert {250, 0, 0xFE0C, 0xFF06} <= layer  # 250, 0, -500, -250 as raw uint16


def test_decimal_and_leading_zero_values_take_the_slow_path():
    s = lms111_scan(values=np.array([93, 80, 86], np.uint16))
    text = encode_scan_a(s).decode()
    slow = text.replace("3 5D 50 56", "3 +93 0050 56")
    got = decode_scan_a(slow.encode(), 0, len(slow))
    assert got.channel("DIST1").values.tolist() == [93, 80, 86]
    with pytest.raises(DecodeError):
        bad = text.replace("3 5D 50 56", "3 5D 5G 56")
        decode_scan_a(bad.encode(), 0, len(bad))
    with pytest.raises(DecodeError):
        bad = text.replace("3 5D 50 56", "3 5D 10000 56")
        decode_scan_a(bad.encode(), 0, len(bad))


def test_malformed_scans_are_decode_errors():
    good = encode_scan_b(lms111_scan())
    with pytest.raises(DecodeError):
        decode_scan_b(good + b"\x00", 0, len(good) + 1)  # a byte left over
    for cut in (10, 60, 500, len(good) - 5):
        with pytest.raises(DecodeError):
            decode_scan_b(good[:cut], 0, cut)
    bad = bytearray(good)
    bad[-2:] = b"\x00\x02"  # event flag 2
    with pytest.raises(DecodeError):
        decode_scan_b(bytes(bad), 0, len(bad))
    a = encode_scan_a(lms111_scan())
    for text in (a + b" 0", a[:-2], a.replace(b" 21D ", b" 21E ")):
        with pytest.raises(DecodeError):
            decode_scan_a(text, 0, len(text))
    # through the connection: an issue carrying the frame, and the stream goes on
    from driver.cola import ProtocolIssue, frame_b

    broken = frame_b(b"sSN LMDscandata " + good[:-1])
    after = encode_telegram(answer("sSN", "LMDscandata", lms111_scan()), Dialect.B)
    conn = ColaConnection(Role.CLIENT)
    conn.receive_data(broken + after)
    issue, t = list(conn.events())
    assert isinstance(issue, ProtocolIssue) and isinstance(issue.error, DecodeError)
    assert issue.raw == broken and issue.offset == 0 and issue.length == len(broken)
    assert isinstance(t, Telegram) and scan_equal(t.args[0], lms111_scan())


def test_encoding_errors_are_local():
    s = lms111_scan()
    d = s.channels16[0]
    with pytest.raises(LocalProtocolError):
        encode_scan_b(s.replace(channels16=(Channel("DIST", 1.0, 0.0, 0, 1, d.values, 16),)))
    with pytest.raises(LocalProtocolError):
        encode_scan_b(s.replace(channels8=(d,)))  # a 16-bit channel in the 8-bit block
    with pytest.raises(LocalProtocolError):
        big = ro(np.array([300], np.uint16))
        encode_scan_a(s.replace(channels8=(Channel("RSSI1", 1.0, 0.0, 0, 1, big, 8),)))
    with pytest.raises(LocalProtocolError):
        encode_scan_b(s.replace(serial_number=-1))
    with pytest.raises(LocalProtocolError):
        encode_scan_a(s.replace(device_name="tab\there"))
    with pytest.raises(LocalProtocolError):
        encode_telegram(answer("sSN", "LMDscandata", "not a scan"), Dialect.B)


def test_helpers():
    s = lms111_scan()
    assert s.channel("DIST1") is s.channels16[0] and s.channel("RSSI1") is None
    assert s.n_beams == 541
    t = s.replace(scan_counter=5)
    assert t.scan_counter == 5 and s.scan_counter == 4
    assert not scan_equal(s, t) and scan_equal(s, s.replace())
    with pytest.raises(AttributeError):
        s.scan_counter = 3  # frozen


# --- property tests ---------------------------------------------------------------------------

u8 = st.integers(0, 255)
u16 = st.integers(0, 0xFFFF)
u32 = st.integers(0, 0xFFFFFFFF)
i32 = st.integers(-(1 << 31), (1 << 31) - 1)
f32 = st.floats(width=32, allow_nan=False)
text = st.text(st.characters(min_codepoint=0x20, max_codepoint=0x7E), max_size=20)
name5 = st.text(st.characters(min_codepoint=0x21, max_codepoint=0x7E), min_size=5, max_size=5)


@st.composite
def channels(draw, bits: int, n: int):
    count = draw(st.integers(0, 3))
    out = []
    for _ in range(count):
        vals = draw(st.lists(st.integers(0, (1 << bits) - 1), min_size=n, max_size=n))
        arr = ro(np.array(vals, np.uint16 if bits == 16 else np.uint8))
        out.append(Channel(draw(name5), draw(f32), draw(f32), draw(i32), draw(u16), arr, bits))
    return tuple(out)


@st.composite
def scans(draw):
    n = draw(st.integers(0, 40))
    return ScanData(
        version=draw(u16),
        device_number=draw(u16),
        serial_number=draw(u32),
        device_status=(draw(u8), draw(u8)),
        telegram_counter=draw(u16),
        scan_counter=draw(u16),
        time_since_startup_us=draw(u32),
        time_of_transmission_us=draw(u32),
        inputs=(draw(u8), draw(u8)),
        outputs=(draw(u8), draw(u8)),
        reserved=draw(u16),
        scan_frequency=draw(u32),
        measurement_frequency=draw(u32),
        encoders=tuple(draw(st.lists(st.tuples(u32, st.integers(-32768, 32767)), max_size=3))),
        channels16=draw(channels(16, n)),
        channels8=draw(channels(8, n)),
        position=draw(st.none() | st.tuples(f32, f32, f32, f32, f32, f32, u8)),
        device_name=draw(st.none() | text),
        comment=draw(st.none() | text),
        timestamp=draw(st.none() | st.builds(DeviceTime, u16, u8, u8, u8, u8, u8, u32)),
        event=draw(st.none() | st.tuples(name5.map(lambda s: s[:4]), u32, u32, i32)),
    )


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(scans())
def test_random_scans_round_trip_both_dialects(s):
    b = encode_scan_b(s)
    a = encode_scan_a(s)
    from_b = decode_scan_b(b, 0, len(b))
    from_a = decode_scan_a(a, 0, len(a))
    assert scan_equal(from_b, s) and scan_equal(from_a, s) and scan_equal(from_a, from_b)
    fast = _scan_a_fast(a, 0, len(a))  # what we encode is what devices send: the compiled pass
    assert fast is not None and scan_equal(fast, s)
    assert encode_scan_b(from_a) == b and encode_scan_a(from_b) == a
    for dialect in Dialect:
        frame = encode_telegram(answer("sRA", "LMDscandata", s), dialect)
        conn = ColaConnection(Role.CLIENT)
        conn.receive_data(frame)
        (t,) = list(conn.events())
        assert t.dialect is dialect and scan_equal(t.args[0], s)


def _ranges_by_numpy(c: Channel) -> np.ndarray:
    """The converter's per-beam float32 arithmetic (driver.lms100._Converter)."""
    r = c.values * np.float32(float(c.scale) * 0.001)
    if c.offset:
        r += np.float32(c.offset)
    r[c.values == 0] = np.nan
    return r


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    vals=st.lists(st.integers(0, 65535), min_size=1, max_size=60),
    scale=st.sampled_from([1.0, 2.0, 0.5, 1.0 / 3.0]) | f32,
    offset=st.sampled_from([0.0, -0.0, 0.25]) | f32,
    name=st.sampled_from(["DIST1", "DIST2"]),
)
def test_the_compiled_pass_gives_a_distance_channels_ranges(vals, scale, offset, name):
    """A lone DIST channel decoded by the compiled CoLa-A pass carries its ranges in m, the
    converter's float32 arithmetic bit for bit; the token-by-token path and a copy with new
    values (dataclasses.replace) carry none."""
    import dataclasses

    from driver.cola.scandata import _scan_a_careful

    arr = ro(np.array(vals, np.uint16))
    s = lms111_scan().replace(channels16=(Channel(name, scale, offset, -450000, 5000, arr, 16),))
    a = encode_scan_a(s)
    fast = _scan_a_fast(a, 0, len(a))
    assert fast is not None and scan_equal(fast, s)
    ch = fast.channels16[0]
    expect = _ranges_by_numpy(s.channels16[0])
    assert ch.metres is not None and ch.metres.dtype == np.float32 and not ch.metres.flags.writeable
    finite = ~np.isnan(expect)
    assert np.array_equal(np.isnan(ch.metres), ~finite)
    assert ch.metres[finite].tobytes() == expect[finite].tobytes()
    assert _scan_a_careful(a, 0, len(a)).channels16[0].metres is None
    assert dataclasses.replace(ch, values=ch.values[:1]).metres is None


def test_only_a_lone_distance_channel_gets_its_ranges():
    vals = ro(np.array([0, 100, 65535], np.uint16))
    lone_rssi = (Channel("RSSI1", 1.0, 0.0, -450000, 5000, vals, 16),)
    two = (Channel("DIST1", 1.0, 0.0, -450000, 5000, vals, 16), *lone_rssi)
    for chans in (lone_rssi, two):
        a = encode_scan_a(lms111_scan().replace(channels16=chans))
        fast = _scan_a_fast(a, 0, len(a))
        assert fast is not None and all(c.metres is None for c in fast.channels16)
    b = encode_scan_b(lms111_scan())
    assert decode_scan_b(b, 0, len(b)).channels16[0].metres is None  # CoLa-B: the converter's


def test_the_compiled_pass_keeps_the_gil():
    from driver.cola.a_to_b import a_to_b_scan

    # a call of some 50 us: giving the GIL up would make its thread wait for it after (jit)
    assert a_to_b_scan.targetoptions["nogil"] is False
