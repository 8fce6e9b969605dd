"""Third-party clients scripted byte for byte over real TCP (cola-lms1xx.md 6.1-6.3, App. A/B)."""

from __future__ import annotations

import itertools
import time

from driver.cola import ColaConnection, Role, Telegram
from tests.fakesensor.clients import stx as _stx
from tests.fakesensor.clients import sum_xor
from tests.fakesensor.conftest import RawClient


def _b(payload: bytes, crc: int) -> bytes:
    """A CoLa-B frame from a payload and the CRC the real device sent (not recomputed)."""
    return b"\x02\x02\x02\x02" + len(payload).to_bytes(4, "big") + payload + bytes([crc])


def _decode(data: bytes) -> list:
    c = ColaConnection(Role.CLIENT)
    c.receive_data(data)
    return list(c.events())


def _answer_b(c: RawClient) -> bytes:
    """The next CoLa-B frame that is not an event, byte for byte (events may arrive any time
    after a subscription; sick_scan_xd buffers, so they may share a read with the answer)."""
    buf = b""
    while True:
        while len(buf) >= 8 and len(buf) >= 9 + int.from_bytes(buf[4:8], "big"):
            n = 9 + int.from_bytes(buf[4:8], "big")
            frame, buf = buf[:n], buf[n:]
            if frame[8:12] != b"sSN ":
                assert buf == b"" or buf[8:12] == b"sSN ", "one answer at a time"
                return frame
        buf += c.sock.recv(65536)


def _answer_a(c: RawClient) -> bytes:
    """The next CoLa-A frame that is not an event, byte for byte."""
    buf = b""
    while True:
        while b"\x03" in buf:
            end = buf.index(b"\x03") + 1
            frame, buf = buf[:end], buf[end:]
            if not frame.startswith(b"\x02sSN "):
                assert buf == b"" or buf.startswith(b"\x02sSN "), "one answer at a time"
                return frame
        buf += c.sock.recv(65536)


# --- clearpath LMS1xx (CoLa-A, port 2111): 6.1 ------------------------------------------------


def test_clearpath_sequence_reaches_streaming(fake_lms_factory):
    fs = fake_lms_factory(ports=2, dialect="a")
    assert fs.wait_for(lambda: fs.device.measuring)
    with RawClient(fs.ports[0]) as c:
        # each answer must come whole in ONE read(100), alone, under 100 bytes
        def step(request: str) -> bytes:
            got = c.one_read(_stx(request), 100)
            assert got.startswith(b"\x02") and got.endswith(b"\x03") and got.count(b"\x03") == 1
            assert len(got) < 100
            return got

        assert step("sMN SetAccessMode 03 F4724744") == _stx("sAN SetAccessMode 1")
        assert step("sRN LMPscancfg") == _stx("sRA LMPscancfg 1388 1 1388 FFF92230 225510")
        assert step("sRN LMPoutputRange") == _stx("sRA LMPoutputRange 1 1388 FFF92230 225510")
        assert step("sWN LMDscandatacfg 01 00 1 1 0 00 00 0 0 0 0 +1") == _stx("sWA LMDscandatacfg")
        assert step("sMN LMCstartmeas") == _stx("sAN LMCstartmeas 0")
        st = step("sRN STlms")
        assert st.startswith(b"\x02sRA STlms ") and int(st[10:].split()[0]) == 7  # sscanf(buf+10)
        assert step("sMN Run") == _stx("sAN Run 1")
        assert step("sEN LMDscandata 1") == _stx("sEA LMDscandata 1")
        scans = c.scans(5, timeout=2.0)
    counters = [s.scan_counter for s in scans]
    assert counters == list(range(counters[0], counters[0] + 5))
    for s in scans:
        assert s.channel("DIST1").values.shape == (541,)
        rssi = s.channel("RSSI1")  # remission on, 16-bit, as clearpath configured
        assert rssi is not None and rssi.bits == 16 and rssi in s.channels16
        assert s.scan_frequency == 5000
    gaps = [b.time_since_startup_us - a.time_since_startup_us for a, b in itertools.pairwise(scans)]
    assert gaps == [20000] * 4


def test_clearpath_stop_and_restart(fake_lms_factory):
    fs = fake_lms_factory(dialect="a", spinup=0.2)
    assert fs.wait_for(lambda: fs.device.measuring)
    with RawClient(fs.ports[0]) as c:
        assert c.one_read(_stx("sMN SetAccessMode 03 F4724744")) == _stx("sAN SetAccessMode 1")
        assert c.one_read(_stx("sMN LMCstopmeas")) == _stx("sAN LMCstopmeas 0")
        assert c.one_read(_stx("sRN STlms")).startswith(b"\x02sRA STlms 3 ")
        assert c.one_read(_stx("sMN LMCstartmeas")) == _stx("sAN LMCstartmeas 0")
        first = int(c.one_read(_stx("sRN STlms"))[10:].split()[0])
        assert 4 <= first <= 7  # spinning up (or already done on a slow machine)
        assert fs.wait_for(lambda: fs.device.measuring)
        assert c.one_read(_stx("sRN STlms")).startswith(b"\x02sRA STlms 7 ")
        assert c.one_read(_stx("sMN Run")) == _stx("sAN Run 1")
        assert c.one_read(_stx("sEN LMDscandata 1")) == _stx("sEA LMDscandata 1")
        scans = c.scans(8)
    # the scan counter restarted with the new measuring run; its first scans carry 01 00
    assert scans[0].scan_counter < 8
    for s in scans:
        assert s.device_status == ((1, 0) if s.scan_counter < 7 else (0, 0))


# --- sick_scan_xd (CoLa-B, port 2112): 6.2 and Appendix B --------------------------------------

_FIELD_CRC = [0xFD, 0xEC, 0xC0, 0x02, 0x05, 0x04, 0x07, 0x06, 0x09, 0x08]
_FIELD_CRC += [0x33, 0x32, 0x31, 0x30, 0x37, 0x36, 0x35, 0x34, 0x3B, 0x3A]
_FIELD_CRC += [0x30, 0x31, 0x32, 0x33, 0x34, 0x35, 0x36, 0x37, 0x38, 0x39]


def _sick_field_request(i: int) -> bytes:
    body = b"sRN field" + f"{i:03d}".encode()
    return bytes.fromhex("020202020000000c") + body + bytes([sum_xor(body)])


def test_sick_scan_xd_startup_reaches_streaming(fake_lms_factory):
    # power up at 25 Hz so that sick_scan_xd's mLMPsetscancfg (50 Hz) re-spins the device and
    # its SCdevicestate polling sees 0 until the spin-up is over
    fs = fake_lms_factory(ports=2, dialect="b", frequency=25.0, respin=3600.0)
    assert fs.wait_for(lambda: fs.device.measuring)
    with RawClient(fs.ports[1]) as c:

        def exact(request_hex: str, payload: bytes, crc: int) -> None:
            c.send(bytes.fromhex(request_hex))
            got = _answer_b(c)
            assert got == _b(payload, crc), (request_hex, got.hex())

        def values(request_hex: str) -> Telegram:
            got = c.one_read(bytes.fromhex(request_hex), 65536)
            events = _decode(got)
            assert len(events) == 1 and isinstance(events[0], Telegram)
            return events[0]

        probe = "020202020000001173524e205343646576696365737461746530"
        assert values(probe).args == (1,)  # before login: ready
        exact(
            "0202020200000017734d4e205365744163636573734d6f64652003f4724744b3",
            b"sAN SetAccessMode \x01",
            0x38,
        )
        exact("020202020000000f73574e204549487374436f6c61200109", b"sWA EIHstCola ", 0x07)
        exact(
            "020202020000001373524e204669726d7761726556657273696f6e24",
            b"sRA FirmwareVersion \x00\x09V1.80.2  ",
            0x5F,
        )
        exact(probe, b"sRA SCdevicestate \x00", 0x1F)  # logged in
        exact("020202020000000a73524e204f446f70726841", b"sRA ODoprh \x00\x00\x04\x56", 0x3C)
        exact("020202020000000a73524e204f447077726352", b"sRA ODpwrc \x00\x00\x00\x3f", 0x42)
        exact(
            "020202020000001073524e204c6f636174696f6e4e616d6555",
            b"sRA LocationName \x00\x0bnot defined",
            0x45,
        )
        read_range = "020202020000001273524e204c4d506f757470757452616e67655e"
        assert values(read_range).args == (1, 5000, -450000, 2250000)
        exact(
            "020202020000002173574e204c4d506f757470757452616e676520000100001388fff922330022550d8c",
            b"sWA LMPoutputRange ",
            0x74,
        )
        exact(
            read_range,
            b"sRA LMPoutputRange " + bytes.fromhex("000100001388fff922330022550d"),
            0x86,
        )
        for i in range(30):  # back-to-back, the real LMS111 bytes
            got = c.one_read(_sick_field_request(i), 65536)
            assert got[8 : 8 + 13] == f"sRA field{i:03d} ".encode()
            assert got[-1] == _FIELD_CRC[i] and len(got) == int.from_bytes(got[4:8], "big") + 9
        exact(
            "020202020000001173524e204c4944696e70757473746174650f",
            b"sRA LIDinputstate " + bytes.fromhex("00010000000002020202 0000".replace(" ", "")),
            0x21,
        )
        exact(
            "020202020000002073574e204c4d447363616e64617461636667200100000000000000000001000143",
            b"sWA LMDscandatacfg ",
            0x4D,
        )
        exact(
            "020202020000001273524e204c4d447363616e6461746163666767",
            b"sRA LMDscandatacfg " + bytes.fromhex("01000000000000000000010001"),
            0x49,
        )
        cfg = values(
            "0202020200000025734d4e206d4c4d507365747363616e6366672000001388000100001388"
            "fff922300022551021"
        )
        assert cfg.command == "sAN mLMPsetscancfg"
        assert cfg.args == (0, 5000, 1, 5000, -450000, 2250000)
        assert values("020202020000000e73524e204c4d507363616e63666763").args == (
            5000,
            1,
            5000,
            -450000,
            2250000,
        )
        exact("020202020000000c73454e204c4645726563200142", b"sEA LFErec \x01", 0x4D)
        exact(
            "020202020000001473454e204c49446f75747075747374617465200150",
            b"sEA LIDoutputstate \x01",
            0x5F,
        )
        exact(
            "020202020000001373454e204c4944696e7075747374617465200139",
            b"sEA LIDinputstate \x01",
            0x36,
        )
        exact("0202020200000010734d4e204c4d4373746172746d65617368", b"sAN LMCstartmeas \x00", 0x44)
        exact("0202020200000007734d4e2052756e19", b"sAN Run \x01", 0x34)
        # Run applied 50 Hz: the device re-spins; sick_scan_xd polls SCdevicestate until 1
        c.send(bytes.fromhex(probe))
        assert c.next_telegram(skip_events=True).args == (0,)
        with fs.device.lock:
            fs.device.finish_delay(time.monotonic())
        c.send(bytes.fromhex(probe))
        assert c.next_telegram(skip_events=True).args == (1,)
        c.send(bytes.fromhex("020202020000001173454e204c4d447363616e64617461200133"))
        assert c.next_telegram(skip_events=True).command == "sEA LMDscandata"
        events = []
        scans = []
        while len(scans) < 5:
            ev = c.next_telegram()
            (scans if ev.name == "LMDscandata" else events).append(ev)
        scans = [t.args[0] for t in scans]
        while not events:  # the LIDoutputstate event follows ~200 ms after the subscription
            ev = c.next_telegram()
            if ev.name == "LIDoutputstate":
                events.append(ev)
    assert [s.scan_frequency for s in scans] == [5000] * 5
    assert all(s.timestamp is not None for s in scans)  # time flag set by LMDscandatacfg
    assert all(s.channel("DIST1").values.shape == (541,) for s in scans)
    assert scans[0].channel("DIST1").start_angle == -450000  # -449997 snapped to the grid
    assert [s.scan_counter for s in scans] == list(
        range(scans[0].scan_counter, scans[0].scan_counter + 5)
    )
    assert events[0].command == "sSN LIDoutputstate"


def test_sick_scan_xd_dialect_switch(fake_lms_factory):
    """sick_scan_xd probes CoLa-B, gets silence from a CoLa-A device, switches it and reconnects."""
    fs = fake_lms_factory(dialect="a")
    assert fs.wait_for(lambda: fs.device.measuring)
    probe_b = bytes.fromhex("020202020000001173524e205343646576696365737461746530")
    with RawClient(fs.ports[0], timeout=0.3) as c:
        c.send(probe_b)
        assert c.recv_or_nothing() == b""  # a CoLa-A device does not answer CoLa-B
        assert c.one_read(_stx("sRN SCdevicestate")) == _stx("sRA SCdevicestate 1")
        assert c.one_read(_stx("sMN SetAccessMode 3 F4724744")) == _stx("sAN SetAccessMode 1")
        assert c.one_read(_stx("sWN EIHstCola 1")) == _stx("sWA EIHstCola")
    with RawClient(fs.ports[0]) as c:
        assert c.one_read(probe_b) == _b(b"sRA SCdevicestate \x01", 0x1E)
    assert fs.device.dialect.value == "B"  # the setting belongs to the device, not the link


# --- sick-scan-tcp (CoLa-A polling, no login): 6.3 ----------------------------------------------


def test_sick_scan_tcp_polling_without_login(fake_lms_factory):
    fs = fake_lms_factory(dialect="a")
    assert fs.wait_for(lambda: fs.device.measuring)
    assert fs.wait_for(lambda: fs.stats().scans_produced > 3)
    with RawClient(fs.ports[0]) as c:
        for _ in range(3):
            # its bug: every command twice, the second copy the Python repr as text
            c.send(_stx("sRN LMDscandata"))
            c.send(b"\x02b'\\x02sRN LMDscandata\\x03'\x03")
            data = b""
            while not data.endswith(b"\x03"):
                data += c.sock.recv(10240)
            events = _decode(data)
            assert len(events) == 1 and events[0].command == "sRA LMDscandata"
            tokens = data[1:-1].split(b" ")
            assert tokens[:2] == [b"sRA", b"LMDscandata"] and tokens[20] == b"DIST1"
            n = int(tokens[25], 16)
            assert n == 541 and len(tokens[26 : 26 + n]) == 541
        # the repr garbage got no answer (an sFA would desync it)
        assert c.recv_or_nothing(0.2) == b""


def test_sick_scan_xd_cola_a_startup(fake_lms_factory):
    """The same start-up with use_binary_protocol:=false (6.2), incl. its backslash bug."""
    fs = fake_lms_factory(dialect="a")
    assert fs.wait_for(lambda: fs.device.measuring)
    with RawClient(fs.ports[0]) as c:

        def step(request: str, expect: str) -> None:
            c.send(_stx(request))
            assert _answer_a(c) == _stx(expect), request

        step("sRN SCdevicestate", "sRA SCdevicestate 1")
        step("sMN SetAccessMode 3 F4724744", "sAN SetAccessMode 1")
        step("sWN EIHstCola 0", "sWA EIHstCola")
        step("sRN FirmwareVersion", "sRA FirmwareVersion 9 V1.80.2  ")
        step("sRN SCdevicestate", "sRA SCdevicestate 0")
        step("sRN ODoprh", "sRA ODoprh 456")
        step("sRN ODpwrc", "sRA ODpwrc 3F")
        step("sRN LocationName", "sRA LocationName B not defined")
        step("sRN LMPoutputRange", "sRA LMPoutputRange 1 1388 FFF92230 225510")
        step("sWN LMPoutputRange 1 1388 FFF92233 22550D", "sWA LMPoutputRange")
        step("sRN LMPoutputRange", "sRA LMPoutputRange 1 1388 FFF92233 22550D")
        for i in range(30):
            got = c.one_read(_stx(f"sRN field{i:03d}"), 65536)
            (tel,) = _decode(got)
            assert tel.command == f"sRA field{i:03d}" and tel.args
        step("sRN field010", "sRA field010 0")
        step("sRN LIDinputstate", "sRA LIDinputstate 1 0 2 2 2 2 0")
        step("sWN LMDscandatacfg 1 0 0 0 0 0 0 0 0 0 1 1", "sWA LMDscandatacfg")
        step("sRN LMDscandatacfg", "sRA LMDscandatacfg 1 0 0 0 0 0 0 0 0 0 1 1")
        bug = "sMN mLMPsetscancfg " + "".join(
            f"\\x{v:02x}" for v in bytes.fromhex("00001388000100001388fff9223000225510")
        )
        step(bug, "sFA 11")  # COLA_A_INVALID_CHARACTER; sick_scan_xd warns and goes on
        step("sRN LMPscancfg", "sRA LMPscancfg 1388 1 1388 FFF92230 225510")
        step("sEN LFErec 1", "sEA LFErec 1")
        step("sEN LIDoutputstate 1", "sEA LIDoutputstate 1")
        step("sEN LIDinputstate 1", "sEA LIDinputstate 1")
        step("sMN LMCstartmeas", "sAN LMCstartmeas 0")
        step("sMN Run", "sAN Run 1")
        step("sRN SCdevicestate", "sRA SCdevicestate 1")
        step("sEN LMDscandata 1", "sEA LMDscandata 1")
        scans = c.scans(3)
    assert all(s.timestamp is not None and s.channel("DIST1").start_angle == -450000 for s in scans)
