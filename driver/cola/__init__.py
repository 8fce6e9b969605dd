"""The sans-IO CoLa codec (CoLa-A and CoLa-B) shared by the driver and the fake sensor.

Bytes in -> typed telegrams out, telegrams in -> bytes out; no sockets, threads or clocks.

* :class:`ColaConnection` (``Role.CLIENT`` parses device telegrams, ``Role.DEVICE`` requests,
  ``Role.MONITOR`` both): ``receive_data(bytes)`` (``b""`` = EOF), ``next_event()`` ->
  :class:`Telegram` | :class:`ProtocolIssue` | ``NEED_DATA`` | ``EOF``, ``events()``,
  ``send(telegram, dialect) -> bytes``, ``stats`` (:class:`CodecStats`). Dialect per telegram.
* :class:`Telegram` ``(kind, name, args, dialect)``; build them with :func:`request_read`,
  :func:`request_write`, :func:`request_method`, :func:`request_event`, :func:`answer`,
  :func:`sopas_error`. ``args`` are typed per the layout registry (:mod:`driver.cola.layouts`);
  unknown layouts keep :class:`RawArgs`.
* ``LMDscandata`` (``sRA``/``sSN``) carries one :class:`ScanData` (numpy channels, every block);
  :func:`scan_equal` compares two.
* :func:`encode_telegram` frames a telegram; :func:`encode_args` gives only its arguments.
"""

from driver.cola.framing import (
    EOF,
    MAX_FRAME,
    NEED_DATA,
    CodecStats,
    ColaConnection,
    ProtocolIssue,
    encode_telegram,
    frame_a,
    frame_b,
    xor8,
)
from driver.cola.layouts import (
    LAYOUTS,
    Layout,
    decode_payload,
    describe_args,
    encode_args,
    encode_payload,
    layout_for,
    register,
)
from driver.cola.scandata import (
    Channel,
    ScanData,
    channel_equal,
    decode_scan_a,
    decode_scan_b,
    encode_scan_a,
    encode_scan_b,
    example_scan,
    scan_equal,
)
from driver.cola.telegram import (
    DEVICE_KINDS,
    REQUEST_KINDS,
    DeviceTime,
    Dialect,
    RawArgs,
    Role,
    Telegram,
    answer,
    request_event,
    request_method,
    request_read,
    request_write,
    sopas_error,
)
from driver.cola.values import SOPAS_ERRORS, sopas_error_name

__all__ = [
    "DEVICE_KINDS",
    "EOF",
    "LAYOUTS",
    "MAX_FRAME",
    "NEED_DATA",
    "REQUEST_KINDS",
    "SOPAS_ERRORS",
    "Channel",
    "CodecStats",
    "ColaConnection",
    "DeviceTime",
    "Dialect",
    "Layout",
    "ProtocolIssue",
    "RawArgs",
    "Role",
    "ScanData",
    "Telegram",
    "answer",
    "channel_equal",
    "decode_payload",
    "decode_scan_a",
    "decode_scan_b",
    "describe_args",
    "encode_args",
    "encode_payload",
    "encode_scan_a",
    "encode_scan_b",
    "encode_telegram",
    "example_scan",
    "frame_a",
    "frame_b",
    "layout_for",
    "register",
    "request_event",
    "request_method",
    "request_read",
    "request_write",
    "scan_equal",
    "sopas_error",
    "sopas_error_name",
    "xor8",
]
