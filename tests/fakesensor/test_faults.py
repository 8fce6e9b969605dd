"""Each injected fault, as a client over real TCP sees it."""

from __future__ import annotations

import itertools
import socket
import time

import pytest

from driver.cola import Dialect, Telegram, request_event, request_read
from tests.fakesensor.clients import stx as _stx
from tests.fakesensor.conftest import RawClient

SUB_B = bytes.fromhex("020202020000001173454e204c4d447363616e64617461200133")


def _streaming(fake_lms_factory, fault: str, dialect: str = "b", **kw):
    fs = fake_lms_factory(dialect=dialect, faults=[fault], **kw)
    assert fs.wait_for(lambda: fs.device.measuring)
    c = RawClient(fs.ports[0])
    d = Dialect.B if dialect == "b" else Dialect.A
    assert c.request(request_event("LMDscandata", True), d).args == (1,)
    return fs, c


def _reconnect(fs) -> RawClient:
    """A client on the first port as soon as the sensor accepts again (5 s at most)."""
    box: list[RawClient] = []

    def connected() -> bool:
        try:
            box.append(RawClient(fs.ports[0]))
        except ConnectionRefusedError:
            return False
        return True

    assert fs.wait_for(connected, 5.0)
    return box[0]


def test_disconnect_after_n_scans(fake_lms_factory):
    fs, c = _streaming(fake_lms_factory, "disconnect:after=3")
    with c:
        assert len(c.scans(3)) == 3
        with pytest.raises(EOFError):
            c.scans(1)
    assert fs.faults.fired("disconnect") == 1
    with RawClient(fs.ports[0]) as again:  # the next connection works (and is dropped again)
        assert again.request(request_read("SCdevicestate"), Dialect.B).kind == "sRA"


def test_disconnect_with_reset(fake_lms_factory):
    fs, c = _streaming(fake_lms_factory, "disconnect:after=2,rst")
    with c:
        c.scans(2)
        with pytest.raises((ConnectionResetError, EOFError)):
            c.scans(1)
    assert fs.faults.fired("disconnect") == 1


def test_stall(fake_lms_factory):
    fs, c = _streaming(fake_lms_factory, "stall:seconds=0.5,after=2")
    with c:
        first = c.scans(2)
        t0 = time.monotonic()
        later = c.scans(1, timeout=5.0)[0]
        gap = time.monotonic() - t0
    assert gap >= 0.4  # nothing came for the stall (a lower bound, robust under load)
    assert later.scan_counter - first[-1].scan_counter >= 15  # the scans due were dropped
    assert fs.faults.fired("stall") == 1


def test_garbage(fake_lms_factory):
    fs, c = _streaming(fake_lms_factory, "garbage:every=2,bytes=5")
    with c:
        scans = c.scans(6)
        assert c.codec.stats.garbage_bytes == 15  # before scans 2, 4 and 6
    counters = [s.scan_counter for s in scans]
    assert counters == list(range(counters[0], counters[0] + 6))
    assert fs.faults.fired("garbage") == 3


def test_corrupt_checksum(fake_lms_factory):
    _fs, c = _streaming(fake_lms_factory, "corrupt-checksum:every=3")
    with c:
        scans = c.scans(6)  # scans 3, 6, 9 are damaged and dropped by the client's codec
        assert c.codec.stats.bad_checksums >= 2
    counters = [s.scan_counter for s in scans]
    steps = {b - a for a, b in itertools.pairwise(counters)}
    assert steps == {1, 2}


def test_corrupt_in_cola_a_breaks_framing(fake_lms_factory):
    _fs, c = _streaming(fake_lms_factory, "corrupt-checksum:every=2", dialect="a")
    with c:
        scans = c.scans(4)
        assert c.codec.stats.garbage_bytes > 0
    counters = [s.scan_counter for s in scans]
    assert all(b - a == 2 for a, b in itertools.pairwise(counters))


def test_partial_writes(fake_lms_factory):
    fs = fake_lms_factory(dialect="a", faults=["partial-writes:max=2"])
    with RawClient(fs.ports[0]) as c:
        first = c.one_read(_stx("sRN FirmwareVersion"))
        full = len(_stx("sRA FirmwareVersion 9 V1.80.2  "))
        assert 1 <= len(first) < full  # the answer arrives in pieces, 1 ms apart
        c.codec.receive_data(first)
        tel = c.next_telegram()
        assert tel.args == ("V1.80.2  ",)
    assert fs.faults.fired("partial-writes") >= 1


def test_slow_write(fake_lms_factory):
    fs = fake_lms_factory(dialect="a", faults=["slow-write:bytes_per_s=1000"])
    with RawClient(fs.ports[0]) as c:
        t0 = time.monotonic()
        first = c.one_read(_stx("sRN FirmwareVersion"))
        assert len(first) < len(_stx("sRA FirmwareVersion 9 V1.80.2  "))  # 10-byte chunks
        c.codec.receive_data(first)
        assert c.next_telegram().args == ("V1.80.2  ",)
        assert time.monotonic() - t0 >= 0.015  # 31 bytes cannot come faster than 1000 B/s


def test_refuse(fake_lms_factory):
    fs = fake_lms_factory(dialect="a", faults=["refuse:seconds=0.6,at=0.5"])
    with RawClient(fs.ports[0]) as c:  # before the window: accepted
        assert c.one_read(_stx("sRN SCdevicestate")).startswith(b"\x02sRA")

    def refused() -> bool:
        try:
            socket.create_connection(("127.0.0.1", fs.ports[0]), timeout=1.0).close()
        except ConnectionRefusedError:
            return True
        return False

    assert fs.wait_for(refused, timeout=3.0)
    assert fs.wait_for(lambda: not refused(), timeout=5.0)
    with RawClient(fs.ports[0]) as c:  # the same port is back
        assert c.one_read(_stx("sRN SCdevicestate")).startswith(b"\x02sRA")
    assert fs.faults.fired("refuse") == 1


def test_sfa_and_drop(fake_lms_factory):
    fs = fake_lms_factory(
        dialect="a",
        faults=["sfa:command=FirmwareVersion,code=5", "drop:command=sRN LocationName,count=1"],
    )
    with RawClient(fs.ports[0], timeout=0.3) as c:
        assert c.one_read(_stx("sRN FirmwareVersion")) == _stx("sFA 5")
        c.send(_stx("sRN LocationName"))
        with pytest.raises(TimeoutError):
            c.sock.recv(100)  # silence
        assert c.one_read(_stx("sRN LocationName")) == _stx("sRA LocationName B not defined")
    assert fs.faults.fired("sfa") == 1 and fs.faults.fired("drop") == 1


def test_sfa_to_field029_by_default_code(fake_lms_factory):
    fs = fake_lms_factory(dialect="b", faults=["sfa:command=sRN field029"])
    with RawClient(fs.ports[0]) as c:
        assert c.request(request_read("field028"), Dialect.B).args == (0,)
        err = c.request(request_read("field029"), Dialect.B)
        assert err.kind == "sFA" and err.error_code == 3


def test_restart(fake_lms_factory):
    fs = fake_lms_factory(dialect="a", faults=["restart:after=30,down=0.3"])
    assert fs.wait_for(lambda: fs.device.measuring)
    with RawClient(fs.ports[0]) as c:
        assert c.one_read(_stx("sEN LMDscandata 1")) == _stx("sEA LMDscandata 1")
        with pytest.raises(EOFError):
            c.scans(1000, timeout=5.0)
    assert fs.wait_for(lambda: fs.stats().restarts == 1)

    with _reconnect(fs) as c:
        assert c.one_read(_stx("sRN ODpwrc")) == _stx("sRA ODpwrc 40")  # power-on count +1
        assert fs.wait_for(lambda: fs.device.measuring)  # booted again after its warm-up
        assert c.one_read(_stx("sEN LMDscandata 1")) == _stx("sEA LMDscandata 1")
        scans = c.scans(2)
    assert scans[0].telegram_counter < 5  # counters reset by the power cycle


def test_dialect_change(fake_lms_factory):
    fs = fake_lms_factory(dialect="a", faults=["dialect:after=40,to=b"])
    assert fs.wait_for(lambda: fs.device.measuring)
    with RawClient(fs.ports[0]) as c:
        assert c.one_read(_stx("sEN LMDscandata 1")) == _stx("sEA LMDscandata 1")
        dialects = []
        while Dialect.B not in dialects:
            ev = c.next_event()
            if isinstance(ev, Telegram) and ev.name == "LMDscandata":
                dialects.append(ev.dialect)
        assert dialects[0] is Dialect.A or len(dialects) == 1
        # now the device answers CoLa-B only
        assert c.request(request_read("DeviceIdent"), Dialect.B).dialect is Dialect.B
    assert fs.device.dialect is Dialect.B


def test_restart_keeps_only_what_mEEwriteall_saved(fake_lms_factory):
    fs = fake_lms_factory(dialect="a", warmup=1.0, faults=["restart:after=25,down=0.1"])
    with RawClient(fs.ports[0]) as c:
        assert c.one_read(_stx("sMN SetAccessMode 3 F4724744")) == _stx("sAN SetAccessMode 1")
        assert c.one_read(_stx("sWN LocationName B saved place")) == _stx("sWA LocationName")
        assert c.one_read(_stx("sMN mEEwriteall")) == _stx("sAN mEEwriteall 1")
        assert c.one_read(_stx("sWN LocationName 8 volatile")) == _stx("sWA LocationName")
        assert c.one_read(_stx("sRN LocationName")) == _stx("sRA LocationName 8 volatile")
        assert fs.stats().restarts == 0  # all of this happened before the restart
        c.sock.settimeout(5.0)
        assert c.sock.recv(100) == b""  # the restart drops the client
    assert fs.wait_for(lambda: fs.stats().restarts == 1)
    with _reconnect(fs) as c:
        assert c.one_read(_stx("sRN LocationName")) == _stx("sRA LocationName B saved place")
