"""The sans-IO CoLa codec (CoLa-A and CoLa-B) shared by the driver and the fake sensor.

See /work/codec-contract.md and cola-lms1xx.md. Bytes in -> :class:`Telegram` out via
:class:`ColaConnection`; telegrams in -> bytes out via :meth:`ColaConnection.send` or
:func:`encode_telegram`.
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
    "CodecStats",
    "ColaConnection",
    "DeviceTime",
    "Dialect",
    "Layout",
    "ProtocolIssue",
    "RawArgs",
    "Role",
    "Telegram",
    "answer",
    "decode_payload",
    "describe_args",
    "encode_args",
    "encode_payload",
    "encode_telegram",
    "frame_a",
    "frame_b",
    "layout_for",
    "register",
    "request_event",
    "request_method",
    "request_read",
    "request_write",
    "sopas_error",
    "sopas_error_name",
    "xor8",
]
