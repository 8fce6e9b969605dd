"""CoLa value codecs for both dialects (cola-lms1xx.md 1.1, 1.2, 8.6).

CoLa-B: big-endian integers, IEEE-754 float32, strings with a uint16 (or uint8) length.
CoLa-A: one token per value; the device writes uppercase hex without leading zeros (two's
complement at the field width for signed values), floats as exactly 8 hex digits of their bits;
on input hex *or* signed decimal (``+5000``, ``-450000``) is accepted. Strings are a hex length
token, one space, then exactly that many characters (which may include spaces).

Parsers raise :class:`~driver.errors.DecodeError` (bad peer input); formatters raise
:class:`~driver.errors.LocalProtocolError` (a value we cannot send).
"""

from __future__ import annotations

import struct

from driver.errors import DecodeError, LocalProtocolError

_F32 = struct.Struct(">f")
_U32 = struct.Struct(">I")

#: SOPAS ``sFA`` error code -> name (cola-lms1xx.md section 2, after sick_scan_xd SopasBase.cpp).
SOPAS_ERRORS: dict[int, str] = {
    0: "Sopas_Ok",
    1: "METHODIN_ACCESSDENIED",
    2: "METHODIN_UNKNOWNINDEX",
    3: "VARIABLE_UNKNOWNINDEX",
    4: "LOCALCONDITIONFAILED",
    5: "INVALID_DATA",
    6: "UNKNOWN_ERROR",
    7: "BUFFER_OVERFLOW",
    8: "BUFFER_UNDERFLOW",
    9: "ERROR_UNKNOWN_TYPE",
    10: "VARIABLE_WRITE_ACCESSDENIED",
    11: "UNKNOWN_CMD_FOR_NAMESERVER",
    12: "UNKNOWN_COLA_COMMAND",
    13: "METHODIN_SERVER_BUSY",
    14: "FLEX_OUT_OF_BOUNDS",
    15: "EVENTREG_UNKNOWNINDEX",
    16: "COLA_A_VALUE_OVERFLOW",
    17: "COLA_A_INVALID_CHARACTER",
    18: "OSAI_NO_MESSAGE",
    19: "OSAI_NO_ANSWER_MESSAGE",
    20: "INTERNAL",
    21: "HubAddressCorrupted",
    22: "HubAddressDecoding",
    23: "HubAddressAddressExceeded",
    24: "HubAddressBlankExpected",
    25: "AsyncMethodsAreSuppressed",
    26: "ComplexArraysNotSupported",
}


def sopas_error_name(code: int) -> str:
    """The short SOPAS name of an ``sFA`` code (``3`` -> ``VARIABLE_UNKNOWNINDEX``)."""
    return SOPAS_ERRORS.get(code, f"UNKNOWN_SOPAS_ERROR_{code}")


_HEXCHARS = b"0123456789ABCDEFabcdef"


def _parse_number(token: bytes) -> tuple[int, bool]:
    """A CoLa-A number token -> (value, was_decimal). Hex unless it starts with + or -."""
    if not token:
        raise DecodeError("empty CoLa-A number token")
    first = token[0]
    if first == 0x2B or first == 0x2D:  # '+' / '-': signed decimal
        digits = token[1:]
        if not digits or digits.translate(None, b"0123456789"):
            raise DecodeError(f"bad CoLa-A decimal number {token!r}")
        value = int(digits)
        return (-value if first == 0x2D else value), True
    if token.translate(None, _HEXCHARS):
        raise DecodeError(f"bad CoLa-A hex number {token!r}")
    return int(token, 16), False


def parse_a_uint(token: bytes, bits: int) -> int:
    """Parse an unsigned CoLa-A token of ``bits`` width: hex (``1388``) or ``+5000``."""
    if token and not token.translate(None, _HEXCHARS):  # fast path: plain hex
        value = int(token, 16)
    else:
        value, _ = _parse_number(token)
    if value < 0 or value >> bits:
        raise DecodeError(f"CoLa-A value {token!r} out of range for uint{bits}")
    return value


def parse_a_int(token: bytes, bits: int) -> int:
    """Parse a signed CoLa-A token: two's complement hex (``FFF92230``) or ``-450000``/``+1``."""
    if token and not token.translate(None, _HEXCHARS):
        value, decimal = int(token, 16), False
    else:
        value, decimal = _parse_number(token)
    if decimal:
        if not -(1 << (bits - 1)) <= value < (1 << (bits - 1)):
            raise DecodeError(f"CoLa-A value {token!r} out of range for int{bits}")
        return value
    if value >> bits:
        raise DecodeError(f"CoLa-A value {token!r} out of range for int{bits}")
    if value >> (bits - 1):
        value -= 1 << bits
    return value


def parse_a_float(token: bytes) -> float:
    """Parse a CoLa-A float32: 8 hex digits of the IEEE-754 bits (``3F800000`` -> 1.0)."""
    if len(token) != 8 or token.translate(None, _HEXCHARS):
        raise DecodeError(f"bad CoLa-A float32 {token!r} (need 8 hex digits)")
    return _F32.unpack(_U32.pack(int(token, 16)))[0]


def format_a_uint(value: int, bits: int) -> str:
    """Format an unsigned value as CoLa-A: uppercase hex, no leading zeros (``0`` for zero)."""
    if not isinstance(value, int) or value < 0 or value >> bits:
        raise LocalProtocolError(f"{value!r} is not a uint{bits}")
    return f"{value:X}"


def format_a_int(value: int, bits: int) -> str:
    """Format a signed value as CoLa-A: two's complement uppercase hex at the field width."""
    if not isinstance(value, int) or not -(1 << (bits - 1)) <= value < (1 << (bits - 1)):
        raise LocalProtocolError(f"{value!r} is not an int{bits}")
    return f"{value & ((1 << bits) - 1):X}"


def format_a_float(value: float) -> str:
    """Format a float32 as CoLa-A: always 8 uppercase hex digits (``3F800000``)."""
    try:
        return f"{_U32.unpack(_F32.pack(value))[0]:08X}"
    except (struct.error, TypeError) as exc:
        raise LocalProtocolError(f"{value!r} is not a float32: {exc}") from exc
