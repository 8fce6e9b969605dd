"""The worked examples and the Appendix A / B test vectors of cola-lms1xx.md, both dialects."""

from __future__ import annotations

import pytest

from driver import cola
from driver.errors import LocalProtocolError


def decode_one(frame: bytes, role: cola.Role = cola.Role.MONITOR) -> cola.Telegram:
    conn = cola.ColaConnection(role)
    conn.receive_data(frame)
    evs = list(conn.events())
    assert len(evs) == 1, evs
    assert isinstance(evs[0], cola.Telegram), evs[0]
    assert conn.buffered == 0
    return evs[0]


# Appendix B: sick_scan_xd CoLa-B requests, exact frames, with the constructor that builds each.
APPENDIX_B = [
    (cola.request_read("SCdevicestate"), "020202020000001173524e205343646576696365737461746530"),
    (
        cola.request_method("SetAccessMode", 3, 0xF4724744),
        "0202020200000017734d4e205365744163636573734d6f64652003f4724744b3",
    ),
    (cola.request_write("EIHstCola", 1), "020202020000000f73574e204549487374436f6c61200109"),
    (
        cola.request_read("FirmwareVersion"),
        "020202020000001373524e204669726d7761726556657273696f6e24",
    ),
    (cola.request_read("ODoprh"), "020202020000000a73524e204f446f70726841"),
    (cola.request_read("ODpwrc"), "020202020000000a73524e204f447077726352"),
    (cola.request_read("LocationName"), "020202020000001073524e204c6f636174696f6e4e616d6555"),
    (cola.request_read("LMPoutputRange"), "020202020000001273524e204c4d506f757470757452616e67655e"),
    (
        cola.request_write("LMPoutputRange", 1, 5000, -449997, 2249997),
        "020202020000002173574e204c4d506f757470757452616e676520000100001388fff922330022550d8c",
    ),
    (cola.request_read("field000"), "020202020000000c73524e206669656c643030301d"),
    (cola.request_read("field029"), "020202020000000c73524e206669656c6430323916"),
    (cola.request_read("LIDinputstate"), "020202020000001173524e204c4944696e70757473746174650f"),
    (
        cola.request_write("LMDscandatacfg", 1, 0, 0, 0, 0, 0, 0, 0, 0, 0, 1, 1),
        "020202020000002073574e204c4d447363616e64617461636667200100000000000000000001000143",
    ),
    (cola.request_read("LMDscandatacfg"), "020202020000001273524e204c4d447363616e6461746163666767"),
    (
        cola.request_method("mLMPsetscancfg", 5000, 1, 5000, -450000, 2250000),
        "0202020200000025734d4e206d4c4d507365747363616e6366672000001388000100001388fff922300022551021",
    ),
    (cola.request_read("LMPscancfg"), "020202020000000e73524e204c4d507363616e63666763"),
    (cola.request_event("LFErec", True), "020202020000000c73454e204c4645726563200142"),
    (
        cola.request_event("LIDoutputstate", True),
        "020202020000001473454e204c49446f75747075747374617465200150",
    ),
    (
        cola.request_event("LIDinputstate", True),
        "020202020000001373454e204c4944696e7075747374617465200139",
    ),
    (cola.request_method("LMCstartmeas"), "0202020200000010734d4e204c4d4373746172746d65617368"),
    (cola.request_method("Run"), "0202020200000007734d4e2052756e19"),
    (
        cola.request_event("LMDscandata", True),
        "020202020000001173454e204c4d447363616e64617461200133",
    ),
    (
        cola.request_event("LMDscandata", False),
        "020202020000001173454e204c4d447363616e64617461200032",
    ),
    (cola.request_method("LMCstopmeas"), "020202020000000f734d4e204c4d4373746f706d65617310"),
]


@pytest.mark.parametrize(("tel", "hexframe"), APPENDIX_B, ids=[t.command for t, _ in APPENDIX_B])
def test_appendix_b_requests(tel, hexframe):
    frame = bytes.fromhex(hexframe)
    assert cola.encode_telegram(tel, cola.Dialect.B) == frame
    got = decode_one(frame, cola.Role.DEVICE)
    assert (got.kind, got.name, got.args, got.dialect) == (
        tel.kind,
        tel.name,
        tel.args,
        cola.Dialect.B,
    )


def test_worked_login_example():
    frame = bytes.fromhex(
        "02020202 00000017" + "734D4E205365744163636573734D6F646520" + "03F4724744B3"
    )
    t = decode_one(frame, cola.Role.DEVICE)
    assert t.command == "sMN SetAccessMode" and t.args == (3, 0xF4724744)


def test_clearpath_cola_a_login():
    frame = bytes.fromhex("02734d4e205365744163636573734d6f646520303320463437323437343403")
    t = decode_one(frame, cola.Role.DEVICE)
    assert (t.command, t.args, t.dialect) == ("sMN SetAccessMode", (3, 0xF4724744), cola.Dialect.A)
    # our encoder writes the device form: no leading zeros
    assert cola.encode_telegram(t, cola.Dialect.A) == b"\x02sMN SetAccessMode 3 F4724744\x03"


# (payload, LEN, CRC) test vectors of Appendix B
VECTORS = [
    (b"sRN LMDscandata", 0x0F, 0x05),
    (b"sEN LMDscandata \x01", 0x11, 0x33),
    (b"sEN LMDscandata \x00", 0x11, 0x32),
    (b"sMN LMCstartmeas", 0x10, 0x68),
    (b"sMN LMCstopmeas", 0x0F, 0x10),
    (b"sMN Run", 0x07, 0x19),
    (b"sRN SCdevicestate", 0x11, 0x30),
    (b"sRN STlms", 0x09, 0x3A),
    (b"sRN DeviceIdent", 0x0F, 0x25),
    (b"sWA EIHstCola ", 0x0E, 0x07),
    (b"sFA\x00\x03", 0x05, 0x77),
    (
        b"sMN mLMPsetscancfg " + bytes.fromhex("00001388 0001 00001388 FFF92230 00225510"),
        0x25,
        0x21,
    ),
]


@pytest.mark.parametrize(("payload", "length", "crc"), VECTORS)
def test_len_crc_vectors(payload, length, crc):
    frame = cola.frame_b(payload)
    assert frame[4:8] == length.to_bytes(4, "big")
    assert frame[-1] == crc
    t = decode_one(frame)
    assert cola.encode_telegram(t, cola.Dialect.B) == frame


def test_sfa_both_dialects():
    frame = bytes.fromhex("0202020200000005734641000377")
    t = decode_one(frame, cola.Role.CLIENT)
    assert t == cola.Telegram("sFA", "", (3,), cola.Dialect.B)
    assert t.error_name == "VARIABLE_UNKNOWNINDEX"
    assert cola.encode_telegram(cola.sopas_error(3), cola.Dialect.B) == frame
    assert cola.encode_telegram(cola.sopas_error(3), cola.Dialect.A) == b"\x02sFA 3\x03"
    assert cola.encode_telegram(cola.sopas_error(10), cola.Dialect.A) == b"\x02sFA A\x03"
    t = decode_one(b"\x02sFA 8\x03", cola.Role.CLIENT)
    assert (t.error_code, t.error_name, t.dialect) == (8, "BUFFER_UNDERFLOW", cola.Dialect.A)


# Appendix A: real LMS111 answers (args hex, CRC), their typed values, and the CoLa-A form.
APPENDIX_A = [
    ("sAN", "SetAccessMode", "01", 0x38, (1,), "sAN SetAccessMode 1"),
    ("sWA", "EIHstCola", "", 0x07, (), "sWA EIHstCola"),
    (
        "sRA",
        "FirmwareVersion",
        "0009 56312e38302e322020",
        0x5F,
        ("V1.80.2  ",),
        "sRA FirmwareVersion 9 V1.80.2  ",
    ),
    ("sRA", "SCdevicestate", "00", 0x1F, (0,), "sRA SCdevicestate 0"),
    ("sRA", "ODoprh", "00000456", 0x3C, (0x456,), "sRA ODoprh 456"),
    ("sRA", "ODpwrc", "0000003f", 0x42, (63,), "sRA ODpwrc 3F"),
    (
        "sRA",
        "LocationName",
        "000b 6e6f7420646566696e6564",
        0x45,
        ("not defined",),
        "sRA LocationName B not defined",
    ),
    (
        "sRA",
        "LMPoutputRange",
        "0001 00001388 fff92233 0022550d",
        0x86,
        (1, 5000, -449997, 2249997),
        "sRA LMPoutputRange 1 1388 FFF92233 22550D",
    ),
    ("sWA", "LMPoutputRange", "", 0x74, (), "sWA LMPoutputRange"),
    (
        "sRA",
        "LIDinputstate",
        "0001 00000000 02020202 0000",
        0x21,
        (1, 0, 2, 2, 2, 2, None),
        "sRA LIDinputstate 1 0 2 2 2 2 0",
    ),
    ("sWA", "LMDscandatacfg", "", 0x4D, (), "sWA LMDscandatacfg"),
    (
        "sRA",
        "LMDscandatacfg",
        "0100 00 00 00 0000 00 00 00 01 0001",
        0x49,
        (1, 0, 0, 0, 0, 0, 0, 0, 0, 0, 1, 1),
        "sRA LMDscandatacfg 1 0 0 0 0 0 0 0 0 0 1 1",
    ),
    ("sAN", "LMCstartmeas", "00", 0x44, (0,), "sAN LMCstartmeas 0"),
    ("sAN", "Run", "01", 0x34, (1,), "sAN Run 1"),
    ("sEA", "LMDscandata", "01", 0x3C, (1,), "sEA LMDscandata 1"),
    ("sEA", "LFErec", "01", 0x4D, (1,), "sEA LFErec 1"),
    ("sEA", "LIDoutputstate", "01", 0x5F, (1,), "sEA LIDoutputstate 1"),
    ("sEA", "LIDinputstate", "01", 0x36, (1,), "sEA LIDinputstate 1"),
    ("sRA", "field010", "00", 0x33, (0,), "sRA field010 0"),
    ("sRA", "field029", "00", 0x39, (0,), "sRA field029 0"),
]


@pytest.mark.parametrize(
    ("kind", "name", "argshex", "crc", "values", "cola_a"),
    APPENDIX_A,
    ids=[f"{k} {n}" for k, n, *_ in APPENDIX_A],
)
def test_appendix_a_answers(kind, name, argshex, crc, values, cola_a):
    payload = f"{kind} {name} ".encode() + bytes.fromhex(argshex)
    frame = cola.frame_b(payload)
    assert frame[-1] == crc
    t = decode_one(frame, cola.Role.CLIENT)
    assert t.args == values
    built = cola.answer(kind, name, *values)
    assert cola.encode_telegram(built, cola.Dialect.B) == frame
    a_frame = cola.encode_telegram(built, cola.Dialect.A)
    assert a_frame == b"\x02" + cola_a.encode() + b"\x03"
    back = decode_one(a_frame, cola.Role.CLIENT)
    assert back.args == values and back.dialect is cola.Dialect.A


def test_lidoutputstate_lms111():
    args = bytes.fromhex(
        "0001 742a9b02 00000000fc 0000000112 010000005d"
        + "0200000000" * 8
        + "0001 07b2 01 01 02 37 23 000061a8"
    )
    frame = cola.frame_b(b"sSN LIDoutputstate " + args)
    assert len(frame) - 9 == 93 and frame[-1] == 0x59
    t = decode_one(frame, cola.Role.CLIENT)
    version, counter, outputs, time = t.args
    assert (version, counter) == (1, 0x742A9B02)
    assert outputs == ((0, 252), (0, 274), (1, 93)) + ((2, 0),) * 8
    assert time == cola.DeviceTime(1970, 1, 1, 2, 55, 35, 25000)
    assert cola.encode_telegram(t, cola.Dialect.B) == frame
    a = cola.encode_telegram(t, cola.Dialect.A)
    assert decode_one(a).args == t.args


FIELD000 = bytes.fromhex(
    "3f800000 00000000 00001388 fff92230 02 01 0001 0029"
    "019affff0176 019bffff0175 019cffff0171 019dffff015f 019effff0154 019fffff0151 01a0ffff0151"
    "01a1ffff0151 01a2ffff0151 01a3ffff0151 01a4ffff0151 01a5ffff0151 01a6ffff0152 01a7ffff0153"
    "01a8ffff0146 01a9ffff0146 01aaffff0146 01abffff0149 01acffff0149 01adffff014b 01aeffff0149"
    "01afffff0149 01b0ffff0149 01b1ffff014a 01b2ffff0143 01b3ffff0143 01b4ffff0143 01b5ffff0148"
    "01b6ffff0148 01b7ffff0148 01b8ffff014d 01b9ffff014e 01baffff014c 01bbffff014a 01bcffff0147"
    "01bdffff0147 01beffff0147 01bfffff014a 01c0ffff0146 01c1ffff0146 01c2ffff0146"
    "0000 0000 0000 0001 0006 4649454c4431 0000"
)


def test_field_configurations():
    frame = cola.frame_b(b"sRA field000 " + FIELD000)
    assert len(frame) - 9 == 299 and frame[-1] == 0xFD
    t = decode_one(frame, cola.Role.CLIENT)
    scale, offset, step, angle0, ftype, number, seg, rect, radial, dyn, names, *rest = t.args
    assert (scale, offset, step, angle0, ftype, number) == (1.0, 0.0, 5000, -450000, 2, 1)
    assert seg[0] == 41 and seg[1:4] == (0x19A, 0xFFFF, 0x176)
    assert rect is None and radial is None and dyn is None
    assert (names, rest) == (1, ["FIELD1", 0])
    assert cola.encode_telegram(t, cola.Dialect.B) == frame
    assert decode_one(cola.encode_telegram(t, cola.Dialect.A)).args == t.args
    f1 = bytes.fromhex(
        "3f800000 00000000 00001388 fff92230 01 02 0000 0001 0019e4b7 045e fffeee90 00000190"
        "00000064 0000 0000 0001 0006 4649454c4432 0000"
    )
    t1 = decode_one(cola.frame_b(b"sRA field001 " + f1))
    assert t1.args[7] == (1696951, 1118, -70000, 400, 100)
    assert cola.frame_b(b"sRA field001 " + f1)[-1] == 0xEC


def test_stlms_both_dialects():
    a = b"\x02sRA STlms 7 0 8 00:00:00 8 01.01.06 0 0 0\x03"
    t = decode_one(a, cola.Role.CLIENT)
    assert t.args == (7, 0, "00:00:00", "01.01.06", 0, 0, 0)
    assert cola.encode_telegram(t, cola.Dialect.A) == a
    b = cola.encode_telegram(t, cola.Dialect.B)
    assert b[4:8] == bytes.fromhex("0000002D") and b[-1] == 0x14
    assert b[8:-1] == b"sRA STlms " + bytes.fromhex(
        "0007 00 0008 30303a30303a3030 0008 30312e30312e3036 00000000 00000000 00000000"
    )


def test_cola_a_strings_with_spaces_and_rms_forms():
    for text, args in [
        (b"sRA LocationName B SN 20439907", ("SN 20439907",)),
        (b"sRA FirmwareVersion A 1.5.1.115R", ("1.5.1.115R",)),
        (b"sRA DItype F RMS2731C-636111", ("RMS2731C-636111",)),
        (
            b"sRA DeviceIdent 10 LMS10x_FieldEval 10 V1.36-21.10.2010",
            ("LMS10x_FieldEval", "V1.36-21.10.2010"),
        ),
    ]:
        t = decode_one(b"\x02" + text + b"\x03")
        assert t.args == args
        assert cola.encode_telegram(t, cola.Dialect.A) == b"\x02" + text + b"\x03"


def test_cola_a_decimal_input_forms():
    t = decode_one(b"\x02sMN mLMPsetscancfg +5000 +1 +5000 -450000 +2250000\x03", cola.Role.DEVICE)
    assert t.args == (5000, 1, 5000, -450000, 2250000)
    t2 = decode_one(b"\x02sMN mLMPsetscancfg 1388 +1 1388 FFF92230 225510\x03", cola.Role.DEVICE)
    assert t2.args == t.args
    t3 = decode_one(b"\x02sWN LMDscandatacfg 01 00 1 1 0 00 00 0 0 0 0 +1\x03", cola.Role.DEVICE)
    assert t3.args == (1, 0, 1, 1, 0, 0, 0, 0, 0, 0, 0, 1)
    ans = cola.answer("sAN", "mLMPsetscancfg", 0, 5000, 1, 5000, -450000, 2250000)
    assert (
        cola.encode_telegram(ans, cola.Dialect.A)
        == b"\x02sAN mLMPsetscancfg 0 1388 1 1388 FFF92230 225510\x03"
    )
    assert cola.encode_args(ans, cola.Dialect.B) == bytes.fromhex(
        "00 00001388 0001 00001388 FFF92230 00225510"
    )


def test_underflowing_string_is_a_decode_issue():
    conn = cola.ColaConnection(cola.Role.DEVICE)
    conn.receive_data(b"\x02sWN LocationName D CVRS\x03")
    (ev,) = list(conn.events())
    assert not isinstance(ev, cola.Telegram)
    assert "runs past" in str(ev.error)
    assert ev.raw == b"\x02sWN LocationName D CVRS\x03" and ev.offset == 0
    assert conn.stats.decode_errors == 1


def test_unknown_layout_stays_raw_and_reencodes():
    frame = bytes.fromhex("0202020200000021") + b"sWN SetActiveApplications \x00\x01FEVL\x00"
    frame = cola.frame_b(frame[8:])
    t = decode_one(frame, cola.Role.DEVICE)
    assert t.args == (cola.RawArgs(cola.Dialect.B, b"\x00\x01FEVL\x00"),)
    assert t.raw.data == b"\x00\x01FEVL\x00"
    assert cola.encode_telegram(t, cola.Dialect.B) == frame
    with pytest.raises(LocalProtocolError):
        cola.encode_telegram(t, cola.Dialect.A)
    with pytest.raises(LocalProtocolError):
        cola.encode_telegram(cola.request_write("SetActiveApplications", 1, 2), cola.Dialect.B)


def test_encode_errors_are_local():
    with pytest.raises(LocalProtocolError):
        cola.encode_telegram(cola.request_write("EIHstCola", 256), cola.Dialect.B)
    with pytest.raises(LocalProtocolError):
        cola.encode_telegram(cola.request_write("EIHstCola"), cola.Dialect.A)
    with pytest.raises(LocalProtocolError):
        cola.encode_telegram(cola.request_write("EIHstCola", 1, 2), cola.Dialect.A)
    with pytest.raises(LocalProtocolError):
        cola.encode_telegram(cola.request_write("LocationName", "a\x01b"), cola.Dialect.A)
    with pytest.raises(LocalProtocolError):
        cola.request_read("bad name")
    with pytest.raises(LocalProtocolError):
        cola.ColaConnection(cola.Role.CLIENT).send(
            cola.answer("sRA", "SCdevicestate", 1), cola.Dialect.B
        )
    with pytest.raises(LocalProtocolError):
        cola.ColaConnection(cola.Role.DEVICE).send(
            cola.request_read("SCdevicestate"), cola.Dialect.B
        )


def test_separator_rules():
    assert (
        cola.encode_telegram(cola.request_read("FirmwareVersion"), cola.Dialect.B)[8:-1]
        == b"sRN FirmwareVersion"
    )
    assert (
        cola.encode_telegram(cola.answer("sWA", "EIHstCola"), cola.Dialect.B)[8:-1]
        == b"sWA EIHstCola "
    )
    assert (
        cola.encode_telegram(cola.answer("sWA", "EIHstCola"), cola.Dialect.A)
        == b"\x02sWA EIHstCola\x03"
    )
    assert cola.encode_telegram(cola.request_read("STlms"), cola.Dialect.A) == b"\x02sRN STlms\x03"
