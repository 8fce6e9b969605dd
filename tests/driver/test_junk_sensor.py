"""A "sensor" that answers only junk, over a real TCP socket: the driver's stats show the bytes
while they arrive (not only when a later frame start or the probe's end closes the stretch)."""

from __future__ import annotations

import contextlib
import random
import threading
import time
from collections.abc import Iterator

import pytest

from driver.errors import ColaTimeoutError
from driver.lms100 import DriverConfig, Lms100
from harness.bench.junk import JunkServer


@pytest.fixture
def junk_server() -> Iterator[JunkServer]:
    """Random bytes without 0x02, 64 KiB every 5 ms."""
    rng = random.Random(1)
    with JunkServer(bytes(b if b != 2 else 3 for b in rng.randbytes(65536)), 0.005) as srv:
        yield srv


def test_junk_is_counted_while_it_comes_and_named_when_the_probe_fails(junk_server):
    sensor = Lms100(
        DriverConfig(url=junk_server.url, dialect="a", request_timeout_s=1.5, reconnect=False)
    )
    failure: list[BaseException] = []

    def connect() -> None:
        try:
            sensor.connect()
        except ColaTimeoutError as exc:
            failure.append(exc)

    t = threading.Thread(target=connect)
    t.start()
    try:
        deadline = time.monotonic() + 1.0  # still inside the probe's 1.5 s
        seen = sensor.stats
        while time.monotonic() < deadline and seen.corrupt_telegrams < 2:
            time.sleep(0.02)
            seen = sensor.stats
        assert not failure  # the probe is still waiting...
        assert seen.garbage_bytes >= 2 * 65536 and seen.corrupt_telegrams >= 2  # ...and it shows
        assert seen.timeouts == 0
    finally:
        t.join(10)
    (exc,) = failure
    assert "answered no SCdevicestate probe" in str(exc)
    assert "bytes that form no telegram" in str(exc)
    st = sensor.stats
    assert st.garbage_bytes >= seen.garbage_bytes and st.corrupt_telegrams >= seen.corrupt_telegrams


def test_a_frame_that_never_ends_shows_as_unframed_then_as_garbage():
    # an STX and then printable bytes without an ETX, 4 KiB every 10 ms: unframed until the
    # 64 KiB bound, skipped and counted after it
    with JunkServer(b"1" * 4096, 0.01, first=b"\x02sRA ") as srv:
        sensor = Lms100(
            DriverConfig(url=srv.url, dialect="a", request_timeout_s=2.5, reconnect=False)
        )
        t = threading.Thread(target=lambda: _connect_quietly(sensor))
        t.start()
        try:
            unframed = _wait(lambda s: s.unframed_bytes >= 8192, sensor)
            assert unframed.garbage_bytes == 0 and unframed.corrupt_telegrams == 0
            over = _wait(lambda s: s.garbage_bytes > 0 and s.corrupt_telegrams >= 1, sensor)
            assert over.unframed_bytes == 0  # the frame was given up at its bound...
        finally:
            t.join(10)
    assert sensor.stats.garbage_bytes >= 65536  # ...and its bytes counted


def _connect_quietly(sensor: Lms100) -> None:
    with contextlib.suppress(ColaTimeoutError):
        sensor.connect()


def _wait(cond, sensor: Lms100, limit_s: float = 2.0):
    deadline = time.monotonic() + limit_s
    while not cond(st := sensor.stats):
        assert time.monotonic() < deadline, st
        time.sleep(0.01)
    return st
