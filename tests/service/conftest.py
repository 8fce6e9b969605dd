"""Fixtures for the service tests: real zenoh sessions on 127.0.0.1, multicast off, OS-picked
ports, and helpers to run ``scanseg`` subprocesses."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from typing import Any

import pytest
import zenoh

from service.zenoh_config import ZenohSettings, open_session

_OURS = ("acquire ", "segment ", "status ", "config ")


def _our_threads() -> list[threading.Thread]:
    return [t for t in threading.enumerate() if t.name.startswith(_OURS)]


@pytest.fixture(autouse=True)
def no_leaked_threads() -> Iterator[None]:
    """Every pipeline / config thread a test started has ended when it is over."""
    before = set(_our_threads())
    yield
    deadline = time.monotonic() + 3.0
    while (left := [t for t in _our_threads() if t not in before]) and time.monotonic() < deadline:
        time.sleep(0.02)
    assert not left, f"leaked threads: {left}"


def free_port() -> int:
    """A port the OS just handed out (zenoh's listen needs an explicit one)."""
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def open_listening(settings: dict[str, Any] | None = None) -> tuple[zenoh.Session, str]:
    """A session listening on a free loopback port (retried if the port was taken meanwhile)."""
    last: Exception | None = None
    for _ in range(5):
        ep = f"tcp/127.0.0.1:{free_port()}"
        try:
            return open_session(ZenohSettings(listen=(ep,), **(settings or {})), "serve"), ep
        except Exception as exc:  # bind race with another process: pick another port
            last = exc
    raise RuntimeError(f"no free port for zenoh: {last}")


def _peer_config(listen: list[str], connect: list[str]) -> zenoh.Config:
    c = zenoh.Config()
    c.insert_json5("mode", json.dumps("peer"))
    c.insert_json5("listen/endpoints", json.dumps(listen))
    c.insert_json5("connect/endpoints", json.dumps(connect))
    c.insert_json5("scouting/multicast/enabled", json.dumps(False))
    c.insert_json5("scouting/delay", json.dumps(0))
    return c


@pytest.fixture
def sessions() -> Iterator[tuple[zenoh.Session, zenoh.Session]]:
    """(publisher side listening on loopback, subscriber side connected to it): plain peers."""
    port = free_port()
    pub = zenoh.open(_peer_config([f"tcp/127.0.0.1:{port}"], []))
    sub = zenoh.open(_peer_config([], [f"tcp/127.0.0.1:{port}"]))
    try:
        yield pub, sub
    finally:
        sub.close()
        pub.close()


@pytest.fixture
def daemon_session() -> Iterator[tuple[zenoh.Session, str]]:
    session, ep = open_listening()
    yield session, ep
    session.close()


@pytest.fixture
def client_factory() -> Iterator[Callable[[str], zenoh.Session]]:
    sessions: list[zenoh.Session] = []

    def make(ep: str) -> zenoh.Session:
        s = open_session(ZenohSettings(connect=(ep,)), "echo")
        sessions.append(s)
        return s

    yield make
    for s in sessions:
        s.close()


class Collector:
    """Samples of a subscription, handed off by the callback (no zenoh calls inside)."""

    def __init__(self) -> None:
        self.samples: list[tuple[str, bytes, float]] = []
        self.alive: list[tuple[str, str]] = []
        self._cond = threading.Condition()

    def on_sample(self, s: zenoh.Sample) -> None:
        with self._cond:
            self.samples.append((str(s.key_expr), s.payload.to_bytes(), time.time()))
            self._cond.notify_all()

    def on_alive(self, s: zenoh.Sample) -> None:
        kind = "up" if s.kind == zenoh.SampleKind.PUT else "down"
        with self._cond:
            self.alive.append((str(s.key_expr), kind))
            self._cond.notify_all()

    def of(self, suffix: str) -> list[tuple[str, bytes, float]]:
        with self._cond:
            return [x for x in self.samples if x[0].endswith(suffix)]

    def wait_for(self, pred: Callable[[Collector], bool], timeout: float = 10.0) -> bool:
        deadline = time.monotonic() + timeout
        with self._cond:
            while not pred(self):
                left = deadline - time.monotonic()
                if left <= 0:
                    return False
                self._cond.wait(min(left, 0.1))
        return True


@pytest.fixture
def collector() -> Collector:
    return Collector()


def wait_matching(publisher: Any, timeout: float = 10.0) -> None:
    """Until a zenoh publisher has a matching subscriber (``matching_status`` is always truthy:
    test ``.matching``)."""
    deadline = time.monotonic() + timeout
    while not publisher.matching_status.matching:
        if time.monotonic() > deadline:
            raise AssertionError("no subscriber matched the publisher")
        time.sleep(0.01)


class Proc:
    """A ``scanseg`` subprocess with its stderr collected."""

    def __init__(self, *argv: str, env: dict[str, str] | None = None) -> None:
        full_env = {k: v for k, v in os.environ.items() if not k.startswith("SCANSEG_")}
        full_env.update(env or {})
        self.popen = subprocess.Popen(
            [sys.executable, "-m", "service.cli.main", *argv],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env=full_env,
        )

    def terminate(self, timeout: float) -> float:
        """SIGTERM; the seconds until exit (raises TimeoutExpired after ``timeout``)."""
        t0 = time.monotonic()
        self.popen.send_signal(signal.SIGTERM)
        self.popen.wait(timeout)
        return time.monotonic() - t0

    def close(self) -> tuple[str, str]:
        if self.popen.poll() is None:
            self.popen.kill()
        out, err = self.popen.communicate(timeout=10)
        return out, err


@pytest.fixture
def procs() -> Iterator[Callable[..., Proc]]:
    started: list[Proc] = []

    def start(*argv: str, env: dict[str, str] | None = None) -> Proc:
        p = Proc(*argv, env=env)
        started.append(p)
        return p

    yield start
    for p in started:
        p.close()


#: a subscriber process (argv[1]: a zenoh endpoint) that prints "ready" after its first sample
#: and then holds its session open until stdin closes: SIGSTOP it to freeze a subscriber
STUCK_SUBSCRIBER = r"""
import json, sys, threading, zenoh
c = zenoh.Config()
c.insert_json5("mode", '"peer"')
c.insert_json5("listen/endpoints", "[]")
c.insert_json5("connect/endpoints", json.dumps([sys.argv[1]]))
c.insert_json5("scouting/multicast/enabled", "false")
c.insert_json5("scouting/delay", "0")
first = threading.Event()
s = zenoh.open(c)
s.declare_subscriber("scanseg/**", lambda sample: first.set())
first.wait(60)
print("ready", flush=True)
sys.stdin.read()
s.close()
"""


def start_stuck_subscriber(ep: str) -> subprocess.Popen[str]:
    """The :data:`STUCK_SUBSCRIBER` process connected to ``ep``."""
    return subprocess.Popen(
        [sys.executable, "-c", STUCK_SUBSCRIBER, ep],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
    )


def release_stuck_subscriber(proc: subprocess.Popen[str]) -> None:
    """SIGCONT, close its stdin (it ends) and wait for it (killed after 10 s)."""
    os.kill(proc.pid, signal.SIGCONT)
    assert proc.stdin is not None
    proc.stdin.close()
    try:
        proc.wait(10)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()
