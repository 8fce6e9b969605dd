"""Byte transports to the sensor, chosen by URL: a plain TCP socket or a pyserial port.

A transport moves bytes and nothing else; the CoLa codec frames them. The interface (after
httpcore's stream): ``open()``, ``read(max_bytes, timeout) -> bytes`` (``b""`` when nothing arrived
within ``timeout`` seconds; :class:`~driver.errors.TransportClosedError` at EOF), ``write(data)``,
``close()``, and the context-manager form. Constructors do no I/O.

URLs (interfaces.md):

* ``tcp://HOST[:PORT]``: port 2111 by default; IPv6 hosts in brackets (``tcp://[::1]:2112``).
* ``serial://DEVICE?baudrate=N[&bytesize=8&parity=N&stopbits=1]``: ``serial:///dev/ttyUSB0``,
  ``serial://COM3``; baud rate 115200 unless given.
* any other URL pyserial's ``serial_for_url`` takes (``loop://``, ``socket://``, ``rfc2217://``,
  ``spy://``, ``hwgrep://``, ``alt://``) is passed to it unchanged.

Serial reads take what the port holds (``read(in_waiting or 1)``), never ``read_until``, which
reads one byte per call (zenoh-and-io-notes.md section 10).
"""

from __future__ import annotations

import abc
import contextlib
import math
import socket
from dataclasses import dataclass
from typing import Self
from urllib.parse import parse_qs, urlsplit

from driver.errors import ConfigError, TransportClosedError, TransportError

#: CoLa port of the LMS1xx (CoLa-A by convention; 2112 is the sick_scan_xd CoLa-B port).
DEFAULT_TCP_PORT = 2111
DEFAULT_BAUDRATE = 115200
#: Schemes handed to ``serial.serial_for_url`` unchanged.
PYSERIAL_SCHEMES = frozenset({"loop", "socket", "rfc2217", "spy", "hwgrep", "alt", "cp2110"})
_SERIAL_PARAMS = frozenset({"baudrate", "bytesize", "parity", "stopbits"})
_BAUDRATES = frozenset(
    {1200, 2400, 4800, 9600, 19200, 38400, 57600, 115200, 230400, 460800, 500000, 921600}
)


@dataclass(frozen=True)
class SensorUrl:
    """A parsed ``--sensor`` URL.

    ``scheme`` is ``"tcp"``, ``"serial"`` or a pyserial scheme (then ``device`` holds the whole URL
    for ``serial_for_url``). ``baudrate`` is bit/s (serial only); ``stopbits`` 1, 1.5 or 2.
    """

    url: str
    scheme: str
    host: str = ""
    port: int = 0
    device: str = ""
    baudrate: int | None = None
    bytesize: int = 8
    parity: str = "N"
    stopbits: float = 1

    @property
    def is_serial(self) -> bool:
        return self.scheme != "tcp"

    def describe(self) -> str:
        """A short human name: ``tcp 10.0.0.2:2111`` or ``serial /dev/ttyUSB0 @ 115200``."""
        if self.scheme == "tcp":
            host = f"[{self.host}]" if ":" in self.host else self.host
            return f"tcp {host}:{self.port}"
        if self.scheme == "serial":
            frame = f"{self.bytesize}{self.parity}{self.stopbits:g}"
            return f"serial {self.device} @ {self.baudrate} {frame}"
        return f"pyserial {self.device}"


def parse_sensor_url(url: str) -> SensorUrl:
    """Parse a sensor URL; raise :class:`ConfigError` saying what is wrong with a bad one."""
    if not isinstance(url, str) or "://" not in url:
        raise ConfigError(
            f"sensor URL {url!r}: expected tcp://HOST[:PORT], serial://DEVICE?baudrate=N "
            "or a pyserial URL such as loop://"
        )
    scheme = url.split("://", 1)[0].lower()
    if scheme == "tcp":
        return _parse_tcp(url)
    if scheme == "serial":
        return _parse_serial(url)
    if scheme in PYSERIAL_SCHEMES:
        return SensorUrl(url=url, scheme=scheme, device=url)
    raise ConfigError(
        f"sensor URL {url!r}: unknown scheme {scheme!r} "
        f"(use tcp, serial or one of {', '.join(sorted(PYSERIAL_SCHEMES))})"
    )


def _parse_tcp(url: str) -> SensorUrl:
    parts = urlsplit(url)
    if parts.path not in ("", "/") or parts.query or parts.fragment:
        raise ConfigError(f"sensor URL {url!r}: tcp URLs take only HOST[:PORT]")
    try:
        host = parts.hostname or ""
        port = parts.port
    except ValueError as exc:  # port out of range or not a number
        raise ConfigError(f"sensor URL {url!r}: bad port ({exc})") from exc
    if not host:
        raise ConfigError(f"sensor URL {url!r}: no host (tcp://HOST[:PORT])")
    if parts.netloc.endswith(":"):
        raise ConfigError(f"sensor URL {url!r}: empty port (tcp://HOST[:PORT])")
    if port == 0:
        raise ConfigError(f"sensor URL {url!r}: port 0 is not a sensor port")
    return SensorUrl(url=url, scheme="tcp", host=host, port=port or DEFAULT_TCP_PORT)


def _parse_serial(url: str) -> SensorUrl:
    rest = url.split("://", 1)[1]
    device, _, query = rest.partition("?")
    if not device:
        raise ConfigError(f"sensor URL {url!r}: no device (serial:///dev/ttyUSB0?baudrate=N)")
    params = parse_qs(query, keep_blank_values=True, strict_parsing=False) if query else {}
    unknown = set(params) - _SERIAL_PARAMS
    if unknown:
        raise ConfigError(
            f"sensor URL {url!r}: unknown parameter(s) {', '.join(sorted(unknown))} "
            f"(known: {', '.join(sorted(_SERIAL_PARAMS))})"
        )

    def one(name: str) -> str | None:
        values = params.get(name)
        if not values:
            return None
        if len(values) > 1:
            raise ConfigError(f"sensor URL {url!r}: {name} given more than once")
        return values[0]

    def choice(name: str, allowed: tuple[str, ...], default: str) -> str:
        """The value of ``name`` (upper case; ``default`` when not given)."""
        given = one(name)
        value = default if given is None else given.upper()
        if value not in allowed:
            raise ConfigError(
                f"sensor URL {url!r}: {name} must be {', '.join(allowed[:-1])} or {allowed[-1]}"
            )
        return value

    baud_s = one("baudrate")
    baudrate = DEFAULT_BAUDRATE
    if baud_s is not None:
        if not baud_s.isdigit() or int(baud_s) <= 0:
            raise ConfigError(f"sensor URL {url!r}: baudrate must be a positive integer")
        baudrate = int(baud_s)
        if baudrate not in _BAUDRATES:
            raise ConfigError(
                f"sensor URL {url!r}: baudrate {baudrate} is not a standard rate "
                f"({', '.join(map(str, sorted(_BAUDRATES)))})"
            )
    stop_s = choice("stopbits", ("1", "1.5", "2"), "1")
    return SensorUrl(
        url=url,
        scheme="serial",
        device=device,
        baudrate=baudrate,
        bytesize=int(choice("bytesize", ("5", "6", "7", "8"), "8")),
        parity=choice("parity", ("N", "E", "O", "M", "S"), "N"),
        stopbits=float(stop_s) if stop_s == "1.5" else int(stop_s),
    )


class Transport(abc.ABC):
    """A byte stream to the sensor. Not thread-safe: one reader/writer thread at a time."""

    url: SensorUrl

    @abc.abstractmethod
    def open(self) -> None:
        """Connect / open the port. Raises :class:`TransportError` on failure."""

    @abc.abstractmethod
    def read(self, max_bytes: int = 65536, timeout: float | None = None) -> bytes:
        """Up to ``max_bytes`` bytes; ``b""`` if none arrived within ``timeout`` s (None: wait).

        Raises :class:`TransportClosedError` when the peer closed the stream and
        :class:`TransportError` when the link failed.
        """

    @abc.abstractmethod
    def write(self, data: bytes) -> None:
        """Write all of ``data``; raises :class:`TransportError` if the link failed."""

    @abc.abstractmethod
    def close(self) -> None:
        """Close; idempotent, never raises."""

    @property
    @abc.abstractmethod
    def is_open(self) -> bool: ...

    @property
    def baudrate(self) -> int | None:
        """Serial line rate in bit/s; ``None`` for TCP (no bandwidth limit to plan for)."""
        return None

    def __enter__(self) -> Self:
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _error(self, what: str) -> TransportError:
        """A :class:`TransportError` naming this sensor: ``"URL: what"``."""
        return TransportError(f"{self.url.describe()}: {what}")

    def _closed(self, what: str) -> TransportClosedError:
        """A :class:`TransportClosedError` (the stream is gone) naming this sensor."""
        return TransportClosedError(f"{self.url.describe()}: {what}")

    def __repr__(self) -> str:
        state = "open" if self.is_open else "closed"
        return f"<{type(self).__name__} {self.url.describe()} {state}>"


def whole_ms(timeout: float | None) -> float | None:
    """``timeout`` (s; None: wait) rounded up to a whole millisecond, negative as 0.

    A read's timeout is what is left of a deadline, so it differs in the last digits from one
    read to the next; each change costs a syscall (a socket's ``settimeout``) or a termios
    reconfiguration (pyserial), once per scan. Rounded up, it stays the same from scan to scan,
    and the wait is what it was: CPython's socket wait (``poll(2)``) takes whole milliseconds,
    rounded up, anyway."""
    if timeout is None:
        return None
    if not timeout > 0.0:  # NaN too
        return 0.0
    return math.ceil(timeout * 1000.0 - 1e-6) / 1000.0  # 0.030000000000000002 s: 30 ms, not 31


class TcpTransport(Transport):
    """A plain TCP socket with ``TCP_NODELAY``; connect and write timeouts in seconds."""

    def __init__(
        self, url: SensorUrl, *, connect_timeout: float = 3.0, write_timeout: float = 2.0
    ) -> None:
        if url.scheme != "tcp":
            raise ConfigError(f"TcpTransport needs a tcp:// URL, got {url.url!r}")
        self.url = url
        self.connect_timeout = connect_timeout
        self.write_timeout = write_timeout
        self._sock: socket.socket | None = None
        self._timeout: float | bool | None = False  # the socket's current timeout (False: unset)

    @property
    def is_open(self) -> bool:
        return self._sock is not None

    def open(self) -> None:
        if self._sock is not None:
            return
        try:
            sock = socket.create_connection(
                (self.url.host, self.url.port), timeout=self.connect_timeout
            )
        except TimeoutError as exc:
            raise self._error(f"connect timed out after {self.connect_timeout:g} s") from exc
        except OSError as exc:
            raise self._error(f"connect failed: {exc}") from exc
        with contextlib.suppress(OSError):
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self._sock = sock
        self._timeout = False

    def _settimeout(self, sock: socket.socket, timeout: float | None) -> None:
        timeout = whole_ms(timeout)
        if timeout != self._timeout:
            sock.settimeout(timeout)
            self._timeout = timeout

    def read(self, max_bytes: int = 65536, timeout: float | None = None) -> bytes:
        sock = self._sock
        if sock is None:
            raise self._closed("transport is not open")
        self._settimeout(sock, timeout)
        try:
            data = sock.recv(max_bytes)
        except (TimeoutError, BlockingIOError):
            return b""
        except (ConnectionResetError, ConnectionAbortedError, BrokenPipeError) as exc:
            raise self._closed(f"connection lost: {exc}") from exc
        except OSError as exc:
            raise self._error(f"read failed: {exc}") from exc
        if not data:
            raise self._closed("the sensor closed the connection")
        return data

    def write(self, data: bytes) -> None:
        sock = self._sock
        if sock is None:
            raise self._closed("transport is not open")
        self._settimeout(sock, self.write_timeout)
        try:
            sock.sendall(data)
        except TimeoutError as exc:
            raise self._error(f"write timed out after {self.write_timeout:g} s") from exc
        except (ConnectionResetError, ConnectionAbortedError, BrokenPipeError) as exc:
            raise self._closed(f"connection lost: {exc}") from exc
        except OSError as exc:
            raise self._error(f"write failed: {exc}") from exc

    def close(self) -> None:
        sock, self._sock = self._sock, None
        if sock is None:
            return
        with contextlib.suppress(OSError):
            sock.shutdown(socket.SHUT_RDWR)
        with contextlib.suppress(OSError):
            sock.close()


class SerialTransport(Transport):
    """A pyserial port (``serial://`` parsed by us, other pyserial URLs via ``serial_for_url``)."""

    def __init__(self, url: SensorUrl, *, write_timeout: float = 2.0) -> None:
        if url.scheme == "tcp":
            raise ConfigError(f"SerialTransport needs a serial URL, got {url.url!r}")
        self.url = url
        self.write_timeout = write_timeout
        self._port = None  # serial.SerialBase once open
        self._timeout: float | bool | None = False
        self._pending_error: TransportError | None = None

    @property
    def is_open(self) -> bool:
        return self._port is not None

    @property
    def baudrate(self) -> int | None:
        if self.url.scheme == "serial":
            return self.url.baudrate
        if self.url.scheme in ("loop", "socket"):
            return None  # pyserial ignores the rate on these: no line to fit
        port = self._port
        return int(port.baudrate) if port is not None else None

    def open(self) -> None:
        if self._port is not None:
            return
        import serial  # pyserial; imported here so TCP users never need the port layer

        try:
            if self.url.scheme == "serial":
                port = serial.Serial(
                    port=None,
                    baudrate=self.url.baudrate or DEFAULT_BAUDRATE,
                    bytesize=self.url.bytesize,
                    parity=self.url.parity,
                    stopbits=self.url.stopbits,
                    timeout=0,
                    write_timeout=self.write_timeout,
                )
                port.port = self.url.device
                port.open()
            else:
                port = serial.serial_for_url(
                    self.url.device, timeout=0, write_timeout=self.write_timeout
                )
        except (serial.SerialException, OSError, ValueError) as exc:
            raise self._error(f"open failed: {exc}") from exc
        self._port = port
        self._timeout = 0
        self._pending_error = None

    def _closed_or_failed(self, exc: BaseException, what: str) -> TransportError:
        text = str(exc)
        if "disconnected" in text or "returned no data" in text or "closed" in text:
            return self._closed(f"{what}: {text}")
        return self._error(f"{what}: {text}")

    def read(self, max_bytes: int = 65536, timeout: float | None = None) -> bytes:
        port = self._port
        if port is None:
            raise self._closed("transport is not open")
        import serial

        if self._pending_error is not None:
            raise self._pending_error
        timeout = whole_ms(timeout)
        try:
            if timeout != self._timeout:
                port.timeout = timeout  # pyserial reconfigures the port (termios) for this
                self._timeout = timeout
            waiting = port.in_waiting
            data = port.read(min(max(waiting, 1), max_bytes))
        except serial.SerialException as exc:
            raise self._closed_or_failed(exc, "read failed") from exc
        except OSError as exc:
            raise self._error(f"read failed: {exc}") from exc
        if data and len(data) < max_bytes:
            try:  # whatever came in meanwhile, without waiting again
                more = port.in_waiting
                if more:
                    data += port.read(min(more, max_bytes - len(data)))
            except (serial.SerialException, OSError) as exc:
                # keep the bytes already read; the failure is raised by the next read
                self._pending_error = self._closed_or_failed(exc, "read failed")
        return bytes(data)

    def write(self, data: bytes) -> None:
        port = self._port
        if port is None:
            raise self._closed("transport is not open")
        import serial

        try:
            written = port.write(data)
            if written is not None and written != len(data):
                raise self._error(f"short write ({written} of {len(data)} bytes)")
        except serial.SerialTimeoutException as exc:
            raise self._error(f"write timed out after {self.write_timeout:g} s") from exc
        except serial.SerialException as exc:
            raise self._closed_or_failed(exc, "write failed") from exc
        except OSError as exc:
            raise self._error(f"write failed: {exc}") from exc

    def close(self) -> None:
        port, self._port = self._port, None
        if port is None:
            return
        with contextlib.suppress(Exception):  # close must never raise
            port.close()


def make_transport(
    url: str | SensorUrl, *, connect_timeout: float = 3.0, write_timeout: float = 2.0
) -> Transport:
    """The transport for ``url``, not yet open (no I/O here)."""
    parsed = url if isinstance(url, SensorUrl) else parse_sensor_url(url)
    if parsed.scheme == "tcp":
        return TcpTransport(parsed, connect_timeout=connect_timeout, write_timeout=write_timeout)
    return SerialTransport(parsed, write_timeout=write_timeout)


def scan_bytes_estimate(beams: int, *, dialect_b: bool, rssi_bits: int = 0) -> int:
    """Bytes of one LMDscandata telegram of ``beams`` points (CoLa-B: 541 DIST1 -> ~1.2 KB).

    CoLa-B: about 100 bytes of header and blocks plus 2 bytes per distance and 1 or 2 per RSSI
    value; CoLa-A hex takes about 1.9 times that (2224 vs 1191 bytes for an LMS111 scan).
    """
    per_beam = 2 + rssi_bits // 8
    size_b = 120 + beams * per_beam + (40 if rssi_bits else 0)
    return size_b if dialect_b else int(size_b * 1.9)


def output_interval_for_link(
    baudrate: int, scan_frequency_hz: float, scan_bytes: int, *, headroom: float = 0.8
) -> int:
    """Smallest LMDscandatacfg output interval n (every n-th scan) whose stream fits the line.

    ``baudrate`` bit/s with 10 bits per byte (8N1); ``headroom`` is the fraction of the line the
    stream may take (answers need room too).
    """
    if baudrate <= 0 or scan_frequency_hz <= 0 or scan_bytes <= 0:
        raise ConfigError("output interval: baud rate, frequency and scan size must be positive")
    bytes_per_s = baudrate / 10.0 * headroom
    n = 1
    while scan_frequency_hz / n * scan_bytes > bytes_per_s:
        n += 1
        if n > 0xFFFF:
            raise ConfigError(f"a {baudrate} bit/s line cannot carry even one scan per interval")
    return n
