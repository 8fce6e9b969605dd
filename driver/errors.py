"""The driver's errors: CoLa protocol, device session, transport, captures.

They derive from the root :class:`scanseg.errors.ScansegError` and mix in the stdlib type that
fits (``except TimeoutError`` works for :class:`ColaTimeoutError`). ``ScansegError`` and
``ConfigError`` are re-exported here for the driver's users.
"""

from __future__ import annotations

from scanseg.errors import ConfigError, ScansegError

__all__ = [
    "AccessDeniedError",
    "CaptureError",
    "ColaError",
    "ColaTimeoutError",
    "ConfigError",
    "ConfigurationRejectedError",
    "DecodeError",
    "DeviceError",
    "FramingError",
    "LocalProtocolError",
    "ProtocolError",
    "RemoteProtocolError",
    "ScansegError",
    "SopasError",
    "TransportClosedError",
    "TransportError",
]


# --- CoLa protocol --------------------------------------------------------------------------


class ColaError(ScansegError):
    """Anything that went wrong speaking CoLa."""


class ProtocolError(ColaError):
    """Bytes or telegrams that break the CoLa rules."""


class LocalProtocolError(ProtocolError, ValueError):
    """We were asked to send something that is not valid CoLa (our bug or bad arguments)."""


class RemoteProtocolError(ProtocolError):
    """The peer sent something that is not valid CoLa (a bad frame, checksum or layout)."""


class FramingError(RemoteProtocolError):
    """A stretch of the byte stream could not be framed (garbage, bad checksum, bad length)."""


class DecodeError(RemoteProtocolError, ValueError):
    """A well-framed telegram whose arguments do not match the expected layout."""


class ColaTimeoutError(ColaError, TimeoutError):
    """No answer (or no scan) within the allowed time."""


class SopasError(ColaError):
    """The device answered ``sFA`` with an error code.

    ``code`` is the numeric code and ``name`` its SOPAS name (e.g. 3, ``VARIABLE_UNKNOWNINDEX``).
    """

    def __init__(self, code: int, name: str, request: str | None = None) -> None:
        self.code = code
        self.name = name
        self.request = request
        where = f" to {request!r}" if request else ""
        super().__init__(f"device answered sFA {code} ({name}){where}")


# --- device session -------------------------------------------------------------------------


class DeviceError(ScansegError):
    """The device refused or failed a step of the session."""


class AccessDeniedError(DeviceError, PermissionError):
    """Login refused (wrong password or level)."""


class ConfigurationRejectedError(DeviceError, ValueError):
    """The device refused a configuration (mLMPsetscancfg status code, invalid combination)."""


class TransportError(ScansegError, ConnectionError):
    """The link to the sensor failed: refused, reset, closed, or a serial port error."""


class TransportClosedError(TransportError):
    """The peer closed the connection (EOF)."""


# --- captures and recordings ----------------------------------------------------------------


class CaptureError(ScansegError, ValueError):
    """A capture or recording file is unreadable or of an unknown format."""
