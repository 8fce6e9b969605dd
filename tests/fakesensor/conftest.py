"""Helpers for the fake-sensor tests: a leak check on every test (the sensors themselves come from
the project's pytest plugin, ``fake_lms`` / ``fake_lms_factory``), and a raw client that reads
like clearpath (one recv per answer) or drains telegrams through the codec."""

from __future__ import annotations

import socket
import threading
import time
from collections.abc import Iterator

import pytest

from driver.cola import ColaConnection, Dialect, Role, Telegram, encode_telegram


def _fs_threads() -> set[threading.Thread]:
    return {t for t in threading.enumerate() if t.name.startswith("fs-")}


@pytest.fixture(autouse=True)
def no_leaked_sensor_threads(fake_lms_server) -> Iterator[None]:
    """Every fake-sensor thread a test started (but the session's shared sensor) has ended."""
    before = _fs_threads()
    yield
    deadline = time.monotonic() + 5.0
    while True:
        shared = fake_lms_server.threads()
        left = {t for t in _fs_threads() - before if t not in shared and t.is_alive()}
        if not left or time.monotonic() > deadline:
            break
        time.sleep(0.01)
    assert not left, f"leaked threads: {left}"


class RawClient:
    """A TCP client speaking bytes; ``answer()`` reads with ONE recv like clearpath does."""

    def __init__(self, port: int, host: str = "127.0.0.1", timeout: float = 5.0) -> None:
        self.sock = socket.create_connection((host, port), timeout=timeout)
        self.sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.codec = ColaConnection(Role.CLIENT)
        self.pending: list[object] = []

    def close(self) -> None:
        self.sock.close()

    def __enter__(self) -> RawClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def send(self, data: bytes) -> None:
        self.sock.sendall(data)

    def recv_or_nothing(self, timeout: float | None = None, size: int = 100) -> bytes:
        """One ``recv(size)``; ``b""`` if nothing came in time. ``timeout`` (s) is set on the
        socket first (and stays set); None keeps the socket's."""
        if timeout is not None:
            self.sock.settimeout(timeout)
        try:
            return self.sock.recv(size)
        except TimeoutError:
            return b""

    def one_read(self, data: bytes, size: int = 100) -> bytes:
        """Send ``data``, then one ``recv(size)``: the whole answer must arrive in it."""
        self.sock.sendall(data)
        return self.sock.recv(size)

    def request(self, tel: Telegram, dialect: Dialect) -> Telegram:
        """Send a telegram and wait for the next non-event telegram."""
        self.sock.sendall(encode_telegram(tel, dialect))
        return self.next_telegram(skip_events=True)

    def next_event(self, timeout: float = 5.0) -> object:
        """The next telegram or ProtocolIssue from the stream."""
        deadline = time.monotonic() + timeout
        while not self.pending:
            self.sock.settimeout(max(0.01, deadline - time.monotonic()))
            data = self.sock.recv(65536)
            self.codec.receive_data(data)
            self.pending.extend(self.codec.events())
            if not data:
                break
        if not self.pending:
            raise EOFError("connection closed")
        return self.pending.pop(0)

    def next_telegram(self, *, skip_events: bool = False, timeout: float = 5.0) -> Telegram:
        while True:
            ev = self.next_event(timeout)
            if not isinstance(ev, Telegram):
                continue
            if skip_events and ev.kind == "sSN":
                continue
            return ev

    def scans(self, n: int, timeout: float = 5.0) -> list:
        """The next ``n`` streamed scans (ScanData), skipping other telegrams."""
        out = []
        while len(out) < n:
            ev = self.next_event(timeout)
            if isinstance(ev, Telegram) and ev.command == "sSN LMDscandata":
                out.append(ev.args[0])
        return out
