"""CoLa-A / CoLa-B value codecs (cola-lms1xx.md 1.1, 1.2, 8.6) and the sFA name table."""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from driver.cola import SOPAS_ERRORS, sopas_error, sopas_error_name, values
from driver.errors import DecodeError, LocalProtocolError

#: the integer parsers by signedness
PARSE = {"uint": values.parse_a_uint, "int": values.parse_a_int}


@pytest.mark.parametrize(
    ("kind", "token", "bits", "value"),
    [
        ("uint", b"3", 8, 3),
        ("uint", b"03", 8, 3),
        ("uint", b"1388", 32, 5000),
        ("uint", b"+5000", 32, 5000),
        ("uint", b"+1", 16, 1),
        ("uint", b"0", 32, 0),
        ("uint", b"21D", 16, 541),
        ("uint", b"5000", 32, 0x5000),  # the pitfall: unsigned decimal without sign is hex
        ("uint", b"ff", 8, 255),  # lower-case accepted on input
        ("int", b"FFF92230", 32, -450000),
        ("int", b"-450000", 32, -450000),
        ("int", b"+2250000", 32, 2250000),
        ("int", b"225510", 32, 2250000),
        ("int", b"FE0C", 16, -500),
        ("int", b"FA", 16, 250),
    ],
)
def test_parse(kind, token, bits, value):
    assert PARSE[kind](token, bits) == value


@pytest.mark.parametrize("token", [b"", b"+", b"-1x", b"G1", b"1 2", b"+-1"])
def test_parse_bad_tokens(token):
    with pytest.raises(DecodeError):
        values.parse_a_uint(token, 32)


@pytest.mark.parametrize(
    ("kind", "token", "bits"),
    [("uint", b"100", 8), ("uint", b"-1", 8), ("int", b"+128", 8), ("int", b"1FFFFFFFF", 32)],
)
def test_parse_out_of_range(kind, token, bits):
    with pytest.raises(DecodeError):
        PARSE[kind](token, bits)


def test_format_device_rules():
    assert values.format_a_uint(5000, 32) == "1388"
    assert values.format_a_uint(0, 16) == "0"
    assert values.format_a_uint(541, 16) == "21D"
    assert values.format_a_int(-450000, 32) == "FFF92230"
    assert values.format_a_int(2250000, 32) == "225510"
    assert values.format_a_int(-500, 16) == "FE0C"
    assert values.format_a_float(1.0) == "3F800000"
    assert values.format_a_float(0.0) == "00000000"
    assert values.format_a_float(2.0) == "40000000"
    assert values.parse_a_float(b"3F800000") == 1.0
    with pytest.raises(DecodeError):
        values.parse_a_float(b"3F8")
    with pytest.raises(LocalProtocolError):
        values.format_a_uint(-1, 8)
    with pytest.raises(LocalProtocolError):
        values.format_a_int(1 << 31, 32)


@given(st.integers(-(1 << 31), (1 << 31) - 1))
def test_int32_roundtrip(v):
    tok = values.format_a_int(v, 32)
    assert tok == tok.upper() and (tok == "0" or not tok.startswith("0"))
    assert values.parse_a_int(tok.encode(), 32) == v
    assert values.parse_a_int(f"{v:+d}".encode(), 32) == v


@given(st.integers(0, (1 << 32) - 1))
def test_uint32_roundtrip(v):
    assert values.parse_a_uint(values.format_a_uint(v, 32).encode(), 32) == v


def test_sopas_names():
    assert sopas_error_name(3) == "VARIABLE_UNKNOWNINDEX"
    assert sopas_error_name(0) == "Sopas_Ok"
    assert sopas_error_name(10) == "VARIABLE_WRITE_ACCESSDENIED"
    assert sopas_error_name(26) == "ComplexArraysNotSupported"
    assert len(SOPAS_ERRORS) == 27
    t = sopas_error(8)
    assert (t.kind, t.name, t.args, t.error_code, t.error_name) == (
        "sFA",
        "",
        (8,),
        8,
        "BUFFER_UNDERFLOW",
    )
    assert t.command == "sFA"
