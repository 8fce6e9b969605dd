"""Field configuration answers (exact LMS111 bytes) and the --fault grammar."""

from __future__ import annotations

import pytest

from driver.cola import Dialect, answer, encode_telegram
from driver.errors import ConfigError
from fakesensor.faults import FaultPlan, parse_fault
from fakesensor.fields import N_FIELDS, field_value

# (field, payload length, CRC) of the real LMS111 answers, cola-lms1xx.md Appendix A
_LMS111 = {0: (299, 0xFD), 1: (69, 0xEC), 2: (75, 0xC0)}
_CRC_3_9 = [0x02, 0x05, 0x04, 0x07, 0x06, 0x09, 0x08]
_CRC_10_29 = [0x33, 0x32, 0x31, 0x30, 0x37, 0x36, 0x35, 0x34, 0x3B, 0x3A]
_CRC_10_29 += [0x30, 0x31, 0x32, 0x33, 0x34, 0x35, 0x36, 0x37, 0x38, 0x39]


def _frame(i: int) -> bytes:
    return encode_telegram(answer("sRA", f"field{i:03d}", *field_value(i)), Dialect.B)


def test_fields_match_the_real_lms111_bytes():
    for i, (length, crc) in _LMS111.items():
        f = _frame(i)
        assert (len(f) - 9, f[-1]) == (length, crc)
    for i, crc in enumerate(_CRC_3_9, start=3):
        assert _frame(i)[-1] == crc
    for i, crc in enumerate(_CRC_10_29, start=10):
        assert _frame(i)[8:-1] == f"sRA field{i:03d} ".encode() + b"\x00"
        assert _frame(i)[-1] == crc
    f1 = _frame(1)[8 + 13 : -1].hex()
    appendix = "3f800000 00000000 00001388 fff92230 01 02 0000 0001 0019e4b7 045e fffeee90"
    appendix += " 00000190 00000064 0000 0000 0001 0006 4649454c4432 0000"
    assert f1 == appendix.replace(" ", "")
    assert field_value(N_FIELDS) is None


def test_fault_grammar():
    s = parse_fault("disconnect:after=5,rst")
    assert (s.kind, s.after, s.rst) == ("disconnect", 5, True)
    assert [n for n in range(1, 12) if s.fires_at(n)] == [6]
    g = parse_fault("garbage:every=3,bytes=4")
    assert [n for n in range(1, 10) if g.fires_at(n)] == [3, 6, 9]
    assert parse_fault("stall:seconds=0.5,after=2").seconds == 0.5
    assert parse_fault("sfa:command=sRN field029,code=0x3").code == 3
    assert parse_fault("dialect:after=10,to=b").count == 1
    assert parse_fault("partial-writes").max == 7
    for bad in (
        "explode",
        "disconnect",
        "stall:seconds=0",
        "garbage:every=0",
        "dialect:after=1,to=c",
        "slow-write:bytes_per_s=x",
        "refuse:seconds=1,bogus=2",
        "status",
        "status:code=2,scans=0",
        "status:code=0x10000",
    ):
        with pytest.raises(ConfigError):
            parse_fault(bad)


def test_status_fault_sets_bits_for_its_scans():
    spec = parse_fault("status:code=0x2,after=3,scans=2")
    assert (spec.kind, spec.code, spec.after, spec.scans) == ("status", 2, 3, 2)
    plan = FaultPlan([spec, parse_fault("status:code=0x104,after=4")])
    assert [plan.device_status(n) for n in range(1, 9)] == [0, 0, 0, 2, 0x106, 0x104, 0x104, 0x104]
    assert plan.fired("status") == 2  # each once, at its first scan
    assert FaultPlan().device_status(5) == 0


def test_sfa_override_counts_and_after():
    plan = FaultPlan([parse_fault("sfa:command=SetAccessMode,after=1,count=2")])
    got = [plan.answer_override("sMN", "SetAccessMode") for _ in range(4)]
    assert got == [None, ("sfa", 2), ("sfa", 2), None]
    assert plan.fired("sfa") == 2
    assert plan.answer_override("sRN", "FirmwareVersion") is None
