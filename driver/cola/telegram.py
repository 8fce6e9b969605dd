"""CoLa telegrams as frozen dataclasses, and the constructors everyone builds them with."""

from __future__ import annotations

import enum
from dataclasses import dataclass
from typing import Any

from driver.cola.values import sopas_error_name
from driver.errors import LocalProtocolError


class Dialect(enum.Enum):
    """CoLa-A (ASCII, STX..ETX) or CoLa-B (binary, 02020202 + length + payload + XOR)."""

    A = "A"
    B = "B"


class Role(enum.Enum):
    """Which end of the connection we are.

    ``CLIENT`` parses what a device sends (answers and events), ``DEVICE`` parses requests.
    ``MONITOR`` (an addition for capture readers) parses both directions.
    """

    CLIENT = "client"
    DEVICE = "device"
    MONITOR = "monitor"


#: Telegram kinds a client sends (requests).
REQUEST_KINDS: frozenset[str] = frozenset({"sRN", "sWN", "sMN", "sEN", "sRI"})
#: Telegram kinds a device sends (answers, events, errors).
DEVICE_KINDS: frozenset[str] = frozenset({"sRA", "sWA", "sAN", "sEA", "sSN", "sFA"})
ALL_KINDS: frozenset[str] = REQUEST_KINDS | DEVICE_KINDS

#: request kind -> the answer kind that normally pairs with it (sFA is always possible too; a
#: different answer kind with the right name is accepted and logged)
ANSWER_KIND: dict[str, str] = {"sRN": "sRA", "sWN": "sWA", "sMN": "sAN", "sEN": "sEA", "sRI": "sRA"}


_obj_new = object.__new__
_obj_setattr = object.__setattr__


def fast_new(cls: type, fields: dict[str, Any]) -> Any:
    """Build a frozen (non-slots) dataclass instance from a complete field dict, skipping the
    per-field ``object.__setattr__`` of the generated ``__init__`` (decoders' hot path only)."""
    obj = _obj_new(cls)
    _obj_setattr(obj, "__dict__", fields)
    return obj


@dataclass(frozen=True)
class RawArgs:
    """Arguments kept as sent, when no layout is known for the telegram.

    ``data`` is, for CoLa-A, the ASCII after ``"<kind> <name> "``; for CoLa-B the bytes after it.
    """

    dialect: Dialect
    data: bytes


@dataclass(frozen=True)
class DeviceTime:
    """The device's calendar time block (LMDscandata, LIDinputstate, LIDoutputstate)."""

    year: int
    month: int
    day: int
    hour: int
    minute: int
    second: int
    microsecond: int

    def isoformat(self) -> str:
        return (
            f"{self.year:04d}-{self.month:02d}-{self.day:02d}T"
            f"{self.hour:02d}:{self.minute:02d}:{self.second:02d}.{self.microsecond:06d}"
        )


@dataclass(frozen=True)
class Telegram:
    """One CoLa telegram.

    ``kind`` is one of ``sRN sRA sWN sWA sMN sAN sEN sEA sSN sFA sRI``; ``name`` the variable,
    method or event (``""`` for ``sFA``). ``args`` holds typed values per the layout registry
    (:mod:`driver.cola.layouts`); a telegram whose layout is unknown has
    ``args == (RawArgs(dialect, data),)`` (or ``()`` when it carried nothing). ``dialect`` is the
    dialect it was framed in, ``None`` when built locally.
    """

    kind: str
    name: str
    args: tuple[Any, ...] = ()
    dialect: Dialect | None = None

    @property
    def command(self) -> str:
        """``"sSN LMDscandata"``; ``"sFA"`` for an error."""
        return self.kind if self.kind == "sFA" else f"{self.kind} {self.name}"

    @property
    def error_code(self) -> int | None:
        """The ``sFA`` code, ``None`` for any other kind."""
        return int(self.args[0]) if self.kind == "sFA" and self.args else None

    @property
    def error_name(self) -> str | None:
        """The SOPAS name of the ``sFA`` code (``VARIABLE_UNKNOWNINDEX``), else ``None``."""
        code = self.error_code
        return None if code is None else sopas_error_name(code)

    @property
    def raw(self) -> RawArgs | None:
        """The :class:`RawArgs` when the layout was unknown, else ``None``."""
        args = self.args
        return args[0] if len(args) == 1 and isinstance(args[0], RawArgs) else None


def _check_name(name: str) -> str:
    if not isinstance(name, str) or not name or " " in name or not name.isascii():
        raise LocalProtocolError(f"bad CoLa name {name!r}")
    return name


def request_read(name: str) -> Telegram:
    """``sRN <name>``: read a variable."""
    return Telegram("sRN", _check_name(name))


def request_write(name: str, *values: Any) -> Telegram:
    """``sWN <name> <values>``: write a variable (values per the layout registry)."""
    return Telegram("sWN", _check_name(name), tuple(values))


def request_method(name: str, *values: Any) -> Telegram:
    """``sMN <name> [values]``: call a method."""
    return Telegram("sMN", _check_name(name), tuple(values))


def request_event(name: str, on: bool) -> Telegram:
    """``sEN <name> 1|0``: subscribe to / unsubscribe from an event."""
    return Telegram("sEN", _check_name(name), (1 if on else 0,))


def answer(kind: str, name: str, *values: Any) -> Telegram:
    """A device telegram: ``answer("sRA", "SCdevicestate", 1)``, ``answer("sSN", ...)``."""
    if kind not in DEVICE_KINDS or kind == "sFA":
        raise LocalProtocolError(f"{kind!r} is not an answer kind (use sopas_error for sFA)")
    return Telegram(kind, _check_name(name), tuple(values))


def sopas_error(code: int) -> Telegram:
    """``sFA <code>``: the device's error answer."""
    if not isinstance(code, int) or not 0 <= code <= 0xFFFF:
        raise LocalProtocolError(f"sFA code {code!r} is not a uint16")
    return Telegram("sFA", "", (code,))
