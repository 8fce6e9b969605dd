"""Device rules over real TCP: access levels, scan configuration, errors, dialects, sessions."""

from __future__ import annotations

import time

from driver.cola import (
    Dialect,
    RawArgs,
    encode_telegram,
    request_method,
    request_read,
    request_write,
)
from tests.fakesensor.clients import stx as _stx
from tests.fakesensor.conftest import RawClient

LOGIN = _stx("sMN SetAccessMode 03 F4724744")


def test_wrong_password_and_levels(fake_lms_factory):
    fs = fake_lms_factory(dialect="a")
    with RawClient(fs.ports[0]) as c:
        assert c.one_read(_stx("sMN SetAccessMode 03 12345678")) == _stx("sAN SetAccessMode 0")
        assert c.one_read(_stx("sMN LMCstartmeas")) == _stx("sFA 1")  # method, level 0
        assert c.one_read(_stx("sWN LMPoutputRange 1 1388 FFF92230 225510")) == _stx("sFA A")
        # maintenance ("main") is below the authorized client level the writes need
        assert c.one_read(_stx("sMN SetAccessMode 2 B21ACE26")) == _stx("sAN SetAccessMode 1")
        assert c.one_read(_stx("sWN LMDscandatacfg 1 0 0 0 0 0 0 0 0 0 1 1")) == _stx("sFA A")
        assert c.one_read(_stx("sMN mLMPsetscancfg +5000 +1 +5000 -450000 +2250000")) == _stx(
            "sFA 1"
        )
        assert c.one_read(_stx("sMN SetAccessMode 3 F4724744")) == _stx("sAN SetAccessMode 1")
        assert c.one_read(_stx("sWN LMPoutputRange 1 1388 FFF92230 225510")) == _stx(
            "sWA LMPoutputRange"
        )
        assert c.one_read(_stx("sWN FirmwareVersion 3 abc")) == _stx("sFA A")  # read-only
        assert c.one_read(_stx("sMN Run")) == _stx("sAN Run 1")  # logs out
        assert c.one_read(_stx("sMN LMCstopmeas")) == _stx("sFA 1")
        assert c.one_read(_stx("sMN SetAccessMode 4 81BE23AA")) == _stx("sAN SetAccessMode 1")


def test_scan_config_validation(fake_lms_factory):
    fs = fake_lms_factory(dialect="a", respin=0.05)
    with RawClient(fs.ports[0]) as c:
        c.one_read(LOGIN)
        bad = c.one_read(_stx("sMN mLMPsetscancfg +5000 +1 +2500 -450000 +2250000"))
        assert bad == _stx("sAN mLMPsetscancfg 2 1388 1 1388 FFF92230 225510")  # 50 Hz/0.25
        assert c.one_read(_stx("sMN mLMPsetscancfg 3E8 1 1388 FFF92230 225510")).startswith(
            b"\x02sAN mLMPsetscancfg 1 "
        )
        assert c.one_read(_stx("sMN mLMPsetscancfg 1388 1 3E8 FFF92230 225510")).startswith(
            b"\x02sAN mLMPsetscancfg 2 "
        )
        assert c.one_read(_stx("sMN mLMPsetscancfg 3E8 1 3E8 FFF92230 225510")).startswith(
            b"\x02sAN mLMPsetscancfg 3 "
        )
        assert c.one_read(_stx("sRN LMPscancfg")) == _stx(
            "sRA LMPscancfg 1388 1 1388 FFF92230 225510"
        )
        for freq, res in ((2500, 2500), (2500, 5000), (5000, 5000)):
            got = c.one_read(_stx(f"sMN mLMPsetscancfg {freq:X} 1 {res:X} FFF92230 225510"))
            assert got == _stx(f"sAN mLMPsetscancfg 0 {freq:X} 1 {res:X} FFF92230 225510")
        c.one_read(_stx("sMN mLMPsetscancfg +2500 +1 +2500 -450000 +2250000"))
        assert c.one_read(_stx("sRN LMPscancfg")) == _stx(
            "sRA LMPscancfg 9C4 1 9C4 FFF92230 225510"
        )
        assert fs.device.resolution == 5000  # takes effect on Run
        c.one_read(_stx("sMN Run"))
        assert fs.device.resolution == 2500 and fs.device.frequency == 2500
        assert fs.wait_for(lambda: fs.device.measuring)
        assert c.one_read(_stx("sEN LMDscandata 1")) == _stx("sEA LMDscandata 1")
        scan = c.scans(1)[0]
    assert scan.scan_frequency == 2500 and scan.channel("DIST1").values.shape == (1081,)
    assert scan.channel("DIST1").step == 2500


def test_errors_and_garbage(fake_lms_factory):
    fs = fake_lms_factory(dialect="b")
    assert fs.wait_for(lambda: fs.device.measuring)
    with RawClient(fs.ports[0]) as c:
        b = Dialect.B
        field030 = c.one_read(encode_telegram(request_read("field030"), b))
        assert field030 == bytes.fromhex("02020202000000057346410003") + b"\x77"  # real LMS511
        assert c.request(request_read("NoSuchVariable"), b).args == (3,)
        assert c.request(request_method("mNoSuchMethod"), b).args == (2,)
        assert c.request(request_write("NoSuchVariable", RawArgs(b, b"\x01")), b).args == (3,)
        # garbage between telegrams is skipped, the session goes on
        c.send(b"\x00\x01garbage\xff\x03")
        assert c.request(request_read("SCdevicestate"), b).args == (1,)
    fs2 = fake_lms_factory(dialect="a")
    assert fs2.wait_for(lambda: fs2.device.measuring)
    with RawClient(fs2.ports[0]) as c:
        c.one_read(LOGIN)
        # sick_scan_xd's CoLa-A bug: binary arguments as literal backslash text
        bug = b"sMN mLMPsetscancfg " + b"".join(
            b"\\x%02x" % v for v in bytes.fromhex("00001388000100001388fff9223000225510")
        )
        assert c.one_read(b"\x02" + bug + b"\x03") == _stx("sFA 11")  # invalid character
        assert c.one_read(_stx("sMN SetAccessMode 3")) == _stx("sFA 8")  # too few arguments
        assert c.one_read(_stx("sRN field030")) == _stx("sFA 3")
        assert c.one_read(_stx("sRN SCdevicestate")) == _stx("sRA SCdevicestate 0")
        assert c.one_read(_stx("sMN Run")) == _stx("sAN Run 1")
        assert c.one_read(_stx("sRN SCdevicestate")) == _stx("sRA SCdevicestate 1")


def test_dialect_rules(fake_lms_factory):
    fs = fake_lms_factory(dialect="a")
    b_probe = bytes.fromhex("020202020000001173524e205343646576696365737461746530")
    with RawClient(fs.ports[0], timeout=0.3) as c:
        c.send(b_probe)
        c.send(_stx("sRN DeviceIdent"))  # only this one is answered
        got = c.sock.recv(200)
        assert got == _stx("sRA DeviceIdent 10 LMS10x_FieldEval 10 V1.36-21.10.2010")
    lenient = fake_lms_factory(dialect="a", lenient=True)
    assert lenient.wait_for(lambda: lenient.device.measuring)
    with RawClient(lenient.ports[0]) as c:
        assert c.one_read(b_probe)[:8] == b"\x02\x02\x02\x02\x00\x00\x00\x13"
        assert c.one_read(_stx("sRN FirmwareVersion")) == _stx("sRA FirmwareVersion 9 V1.80.2  ")
        st = c.one_read(bytes.fromhex("020202020000000973524e2053546c6d733a"))
        assert st[8:18] == b"sRA STlms " and st[18:20] in (
            b"\x00\x07",
            b"\x00\x01",
            b"\x00\x02",
            b"\x00\x04",
            b"\x00\x05",
            b"\x00\x06",
        )


def test_concurrent_clients_have_their_own_sessions(fake_lms_factory):
    fs = fake_lms_factory(ports=2, dialect="a")
    assert fs.wait_for(lambda: fs.device.measuring)
    with RawClient(fs.ports[0]) as a, RawClient(fs.ports[1]) as b, RawClient(fs.ports[0]) as d:
        assert a.one_read(LOGIN) == _stx("sAN SetAccessMode 1")
        assert a.one_read(_stx("sRN SCdevicestate")) == _stx("sRA SCdevicestate 0")
        assert b.one_read(_stx("sRN SCdevicestate")) == _stx("sRA SCdevicestate 1")
        assert b.one_read(_stx("sMN LMCstopmeas")) == _stx("sFA 1")  # b is not logged in
        assert a.one_read(_stx("sEN LMDscandata 1")) == _stx("sEA LMDscandata 1")
        assert b.one_read(_stx("sEN LMDscandata 1")) == _stx("sEA LMDscandata 1")
        sa, sb = a.scans(20), b.scans(6)
        # d never subscribed: nothing is streamed to it
        assert d.recv_or_nothing(0.1) == b""
        assert b.one_read(_stx("sEN LMDscandata 0")).startswith(b"\x02")
    common = {s.scan_counter for s in sa} & {s.scan_counter for s in sb}
    assert common  # the same device scans reached both clients
    st = fs.stats()
    assert st.connections == 3


def test_survives_clients_that_vanish(fake_lms_factory):
    fs = fake_lms_factory(dialect="b")
    assert fs.wait_for(lambda: fs.device.measuring)
    for _ in range(5):  # subscribe and close without reading (sick_scan_xd's shutdown)
        c = RawClient(fs.ports[0])
        c.send(bytes.fromhex("020202020000001173454e204c4d447363616e64617461200133"))
        c.send(bytes.fromhex("020202020000000f734d4e204c4d4373746f706d65617310"))
        c.close()
    time.sleep(0.1)
    with RawClient(fs.ports[0]) as c:
        assert c.request(request_read("SCdevicestate"), Dialect.B).args == (1,)
    assert fs.wait_for(lambda: fs.stats().clients == 0 or fs.stats().clients == 1)
