"""Transports: URL parsing, TCP over real loopback sockets, serial over a pty and pyserial URLs."""

from __future__ import annotations

import os
import socket
import threading
import time

import pytest

from driver.errors import ConfigError, TransportClosedError, TransportError
from driver.transport import (
    DEFAULT_TCP_PORT,
    SerialTransport,
    TcpTransport,
    make_transport,
    output_interval_for_link,
    parse_sensor_url,
    scan_bytes_estimate,
    whole_ms,
)

# --- URL parsing ---------------------------------------------------------------------------


def test_tcp_url_default_port():
    u = parse_sensor_url("tcp://192.168.0.1")
    assert (u.scheme, u.host, u.port) == ("tcp", "192.168.0.1", DEFAULT_TCP_PORT)
    assert not u.is_serial


def test_tcp_url_port_and_ipv6():
    assert parse_sensor_url("tcp://sensor.local:2112").port == 2112
    u = parse_sensor_url("tcp://[::1]:2112")
    assert (u.host, u.port) == ("::1", 2112)
    assert u.describe() == "tcp [::1]:2112"


@pytest.mark.parametrize(
    "url",
    [
        "tcp://",
        "tcp://host:0",
        "tcp://host:",
        "tcp://host:70000",
        "tcp://host:abc",
        "tcp://host:2111/path",
        "tcp://host?x=1",
        "ftp://host",
        "192.168.0.1:2111",
        "",
        "serial://",
        "serial:///dev/ttyUSB0?baudrate=fast",
        "serial:///dev/ttyUSB0?baudrate=12345",
        "serial:///dev/ttyUSB0?speed=9600",
        "serial:///dev/ttyUSB0?parity=X",
        "serial:///dev/ttyUSB0?baudrate=9600&baudrate=19200",
        "serial:///dev/ttyUSB0?stopbits=3",
    ],
)
def test_bad_urls_are_config_errors(url):
    with pytest.raises(ConfigError):
        parse_sensor_url(url)


def test_serial_url_parsed_by_us():
    u = parse_sensor_url("serial:///dev/ttyUSB0?baudrate=57600&parity=e&stopbits=2")
    assert (u.scheme, u.device, u.baudrate, u.parity, u.stopbits) == (
        "serial",
        "/dev/ttyUSB0",
        57600,
        "E",
        2,
    )
    assert parse_sensor_url("serial://COM3").baudrate == 115200
    assert u.is_serial


def test_pyserial_urls_pass_through():
    for url in ("loop://", "socket://127.0.0.1:5000", "rfc2217://host:2217?ign_set_control"):
        u = parse_sensor_url(url)
        assert u.device == url and u.is_serial


def test_make_transport_does_no_io():
    # nothing listens there; the constructor must not try
    t = make_transport("tcp://127.0.0.1:9")
    assert isinstance(t, TcpTransport) and not t.is_open
    assert isinstance(make_transport("serial:///dev/does-not-exist"), SerialTransport)


# --- TCP -----------------------------------------------------------------------------------


class _Server:
    """A one-connection loopback TCP server on an OS-picked port."""

    def __init__(self) -> None:
        self.listener = socket.create_server(("127.0.0.1", 0))
        self.port = self.listener.getsockname()[1]
        self.conn: socket.socket | None = None

    def accept(self) -> socket.socket:
        self.listener.settimeout(5)
        self.conn, _ = self.listener.accept()
        return self.conn

    def close(self) -> None:
        if self.conn is not None:
            self.conn.close()
        self.listener.close()


@pytest.fixture
def server():
    s = _Server()
    yield s
    s.close()


def test_tcp_roundtrip_timeout_and_eof(server):
    with make_transport(f"tcp://127.0.0.1:{server.port}") as t:
        conn = server.accept()
        assert t.is_open
        assert t._sock.getsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY) != 0
        t.write(b"\x02sRN SCdevicestate\x03")
        assert conn.recv(100) == b"\x02sRN SCdevicestate\x03"
        assert t.read(100, timeout=0.05) == b""  # nothing sent: timeout -> b""
        answer = b"\x02sRA SCdevicestate 1\x03"
        conn.sendall(answer)
        got = b""
        for _ in range(50):
            got += t.read(100, timeout=0.2)
            if len(got) >= len(answer):
                break
        assert got == answer
        conn.close()
        with pytest.raises(TransportClosedError):
            for _ in range(10):
                t.read(100, timeout=1.0)
    assert not t.is_open
    t.close()  # idempotent


def test_read_timeouts_are_whole_milliseconds_rounded_up():
    assert whole_ms(None) is None
    assert whole_ms(0.1) == 0.1
    assert whole_ms(0.0999997) == 0.1  # what is left of a 0.1 s deadline
    assert whole_ms(0.030000000000000002) == 0.03  # float error is not a millisecond more
    assert whole_ms(0.0301) == 0.031
    assert whole_ms(1e-9) == 0.001  # a wait stays a wait
    assert whole_ms(0.0) == 0.0
    assert whole_ms(-0.5) == 0.0
    assert whole_ms(float("nan")) == 0.0


def test_tcp_reads_against_a_deadline_keep_one_socket_timeout(server):
    # each read gets what is left of a deadline, different in the last digits; the socket's
    # timeout (a syscall per change) stays the same from read to read
    with make_transport(f"tcp://127.0.0.1:{server.port}") as t:
        server.accept()
        seen = set()
        for left in (0.02, 0.0199996, 0.0199991):
            assert t.read(100, timeout=left) == b""
            seen.add(t._sock.gettimeout())
        assert seen == {0.02}


def test_tcp_read_after_close_raises(server):
    t = make_transport(f"tcp://127.0.0.1:{server.port}")
    with pytest.raises(TransportClosedError):
        t.read(10, timeout=0.01)
    with pytest.raises(TransportClosedError):
        t.write(b"x")


def test_tcp_connect_refused_is_transport_error():
    s = socket.create_server(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()  # nothing listens on this port now
    t = make_transport(f"tcp://127.0.0.1:{port}", connect_timeout=1.0)
    with pytest.raises(TransportError) as info:
        t.open()
    assert isinstance(info.value, ConnectionError)
    assert not t.is_open


def test_tcp_reset_while_writing_is_transport_error(server):
    t = make_transport(f"tcp://127.0.0.1:{server.port}")
    t.open()
    try:
        conn = server.accept()
        conn.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, b"\x01\x00\x00\x00\x00\x00\x00\x00")
        conn.close()  # RST
        server.conn = None
        with pytest.raises(TransportError):
            for _ in range(50):
                t.write(b"x" * 1000)
                t.read(10, timeout=0.01)
    finally:
        t.close()


# --- serial --------------------------------------------------------------------------------


def test_serial_over_pty_reads_chunks():
    master, slave = os.openpty()
    name = os.ttyname(slave)
    try:
        t = make_transport(f"serial://{name}?baudrate=38400")
        assert t.baudrate == 38400
        with t:
            assert t.read(100, timeout=0.05) == b""
            assert t.read(100, timeout=0.0499999) == b""
            assert t._port.timeout == 0.05  # not reconfigured for the last digits
            payload = b"\x02\x02\x02\x02" + bytes(range(256)) * 8
            os.write(master, payload)
            got = b""
            deadline = time.monotonic() + 5
            reads = 0
            while len(got) < len(payload) and time.monotonic() < deadline:
                got += t.read(65536, timeout=0.5)
                reads += 1
            assert got == payload
            assert reads < len(payload) // 4  # chunks, not byte by byte
            t.write(b"\x02sMN Run\x03")
            assert os.read(master, 100) == b"\x02sMN Run\x03"
    finally:
        os.close(master)
        os.close(slave)


def test_serial_open_missing_device_is_transport_error():
    t = make_transport("serial:///dev/scanseg-no-such-tty?baudrate=9600")
    with pytest.raises(TransportError):
        t.open()


def test_loop_url_echoes():
    with make_transport("loop://") as t:
        assert t.baudrate is None
        t.write(b"\x02sRA SCdevicestate 1\x03")
        assert t.read(100, timeout=0.5) == b"\x02sRA SCdevicestate 1\x03"
        assert t.read(100, timeout=0.01) == b""


def test_pyserial_socket_url_eof_is_closed_error(server):
    ready = threading.Event()

    def serve() -> None:
        conn = server.accept()
        ready.set()
        conn.settimeout(5)
        conn.recv(10)  # pyserial's socket:// open() discards what came before: wait for the client
        conn.sendall(b"hello")
        time.sleep(0.1)
        conn.close()
        server.conn = None

    th = threading.Thread(target=serve)
    th.start()
    try:
        with make_transport(f"socket://127.0.0.1:{server.port}") as t:
            ready.wait(5)
            t.write(b"go")
            got = b""
            with pytest.raises(TransportClosedError):
                for _ in range(50):
                    got += t.read(100, timeout=0.2)
            assert got == b"hello"
    finally:
        th.join()


# --- serial bandwidth planning -------------------------------------------------------------


def test_output_interval_fits_the_line():
    size = scan_bytes_estimate(541, dialect_b=True)
    assert 1100 <= size <= 1300  # ~1.2 KB (cola-lms1xx.md 1.3: 1191 B)
    n = output_interval_for_link(115200, 50.0, size)
    assert 50.0 / n * size <= 115200 / 10 * 0.8 < 50.0 / (n - 1) * size
    assert output_interval_for_link(921600, 25.0, size) == 1
    assert scan_bytes_estimate(541, dialect_b=False) > 2000
    with pytest.raises(ConfigError):
        output_interval_for_link(0, 50.0, size)
