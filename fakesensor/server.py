"""The fake sensor's TCP server: every port serves the same :class:`~fakesensor.device.Device`.

Threads: one acceptor (selectors over the listening sockets), one streamer (the device clock:
scans at absolute monotonic deadlines), and per client a reader (bytes -> codec -> device ->
answers) and a writer (one queue; each telegram goes out with one ``send()`` after the fault
manipulator had its say). ``TCP_NODELAY`` is set on every client socket before anything is sent,
so answers are never coalesced. EPIPE / ECONNRESET are a normal close, never a crash; SIGPIPE
cannot kill Python (it ignores the signal and raises ``BrokenPipeError``).

Python API for tests::

    with FakeSensor(ports=(0, 0), dialect="b") as fs:   # on, measuring, OS-picked ports
        fs.host, fs.port, fs.url      # "127.0.0.1", 40123, "tcp://127.0.0.1:40123"
        ...
        fs.stats()          # counters (connections, scans produced / sent, commands, ...)
        fs.faults.fired("garbage")
        fs.truth(scan_counter)   # ground truth of an emitted synthetic scan
"""

from __future__ import annotations

import contextlib
import logging
import os
import queue
import selectors
import socket
import struct
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from driver.cola import ColaConnection, Dialect, Role, answer
from driver.errors import ConfigError
from fakesensor.device import Device, DeviceConfig, Session
from fakesensor.faults import Close, FaultPlan, FaultSpec, Send, Sleep, parse_fault
from fakesensor.sources import ScanSource, SceneSource

log = logging.getLogger("fakesensor")

#: Scans waiting in one client's writer queue beyond this are dropped (a client that stops
#: reading does not make the server buffer without bound).
MAX_QUEUED_SCANS = 64


@dataclass(frozen=True)
class ServerStats:
    """A snapshot of the server's counters."""

    connections: int  # accepted since start
    clients: int  # connected now
    refused: int  # `refuse` fault windows that began (connects fail with ECONNREFUSED in them)
    commands: int  # requests handled
    answers_sent: int
    scans_produced: int  # by the device, since start (all power cycles)
    scans_sent: int  # sSN LMDscandata telegrams written, all clients
    scans_dropped: int  # by full writer queues or stalls
    restarts: int
    protocol_issues: int  # garbage / undecodable stretches received


class _Client:
    def __init__(self, server: FakeSensor, sock: socket.socket, peer: str) -> None:
        self.server = server
        self.sock = sock
        self.peer = peer
        self.codec = ColaConnection(Role.DEVICE)
        self.session: Session = server.device.open_session(peer, time.monotonic())
        self.session.transport = self
        self.manip = server.faults.manipulator()
        self.queue: queue.SimpleQueue[tuple[bytes, bool, bool] | None] = queue.SimpleQueue()
        self.queued_scans = 0
        self._qlock = threading.Lock()
        self.closing = threading.Event()
        self.reset = False
        self.reader = threading.Thread(target=self._read_loop, name=f"fs-read-{peer}", daemon=True)
        self.writer = threading.Thread(
            target=self._write_loop, name=f"fs-write-{peer}", daemon=True
        )

    def start(self) -> None:
        self.writer.start()
        self.reader.start()

    # -- writing
    def enqueue(self, data: bytes, *, is_scan: bool, binary: bool) -> bool:
        if self.closing.is_set():
            return False
        if is_scan:
            with self._qlock:
                if self.queued_scans >= MAX_QUEUED_SCANS:
                    self.server._count("scans_dropped")
                    return False
                self.queued_scans += 1
        self.queue.put((data, is_scan, binary))
        return True

    def _write_loop(self) -> None:
        while True:
            item = self.queue.get()
            if item is None:
                return
            data, is_scan, binary = item
            if is_scan:
                with self._qlock:
                    self.queued_scans -= 1
            if self.closing.is_set():
                continue
            steps = self.manip.steps(data, is_scan=is_scan, binary=binary, now=time.monotonic())
            if is_scan and not steps:
                self.server._count("scans_dropped")
            sent = False
            for step in steps:
                if isinstance(step, Send):
                    try:
                        self.sock.sendall(step.data)
                        sent = True
                    except OSError:  # EPIPE, ECONNRESET, closed: a normal end
                        self.shutdown()
                        break
                elif isinstance(step, Sleep):
                    if self.closing.wait(step.seconds):
                        break
                elif isinstance(step, Close):
                    log.info("client %s: closing (fault)", self.peer)
                    self.shutdown(reset=step.reset)
                    break
            if sent:
                self.server._count("scans_sent" if is_scan else "answers_sent")

    # -- reading
    def _read_loop(self) -> None:
        try:
            while not self.closing.is_set():
                try:
                    data = self.sock.recv(65536)
                except OSError:
                    break
                if not data:
                    break
                self.codec.receive_data(data)
                for event in self.codec.events():
                    try:
                        self._handle(event)
                    except Exception:  # a bug must not kill the session; log it loudly
                        log.exception("client %s: failed to handle %r", self.peer, event)
        finally:
            self._finish()

    def _handle(self, event: Any) -> None:
        kind = getattr(event, "kind", None)
        if kind is None:
            self.server._count("protocol_issues")
            log.info("client %s: skipped %d bytes: %s", self.peer, event.length, event.error)
        else:
            self.server._count("commands")
            log.info("client %s: %s", self.peer, _describe(event))
        now = time.monotonic()
        with self.server.device.lock:
            out = self.server.device.handle(self.session, event, now)
        self.server._streamer_wake.set()
        for item in out:
            if self.server.latency and item.delay > 0:
                time.sleep(item.delay)
            data = self.codec.send(item.telegram, item.dialect)
            self.enqueue(data, is_scan=False, binary=item.dialect is Dialect.B)

    # -- closing
    def shutdown(self, *, reset: bool = False) -> None:
        """Stop this client: the reader wakes, closes the socket (RST if ``reset``), cleans up."""
        if reset:
            self.reset = True
        self.closing.set()
        with contextlib.suppress(OSError):
            self.sock.shutdown(socket.SHUT_RD if reset else socket.SHUT_RDWR)

    def _finish(self) -> None:
        self.closing.set()  # the writer drops what is still queued
        self.queue.put(None)
        if self.reset:
            with contextlib.suppress(OSError):
                self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))
        else:
            with contextlib.suppress(OSError):  # also unblocks a writer stuck in sendall
                self.sock.shutdown(socket.SHUT_RDWR)
        self.writer.join(timeout=5.0)
        with contextlib.suppress(OSError):
            self.sock.close()
        with self.server.device.lock:
            self.server.device.close_session(self.session, time.monotonic())
        with self.server._lock:
            self.server._clients.discard(self)
        log.info("client %s: disconnected", self.peer)


def _realtime_priority() -> None:
    """Run the calling thread (the device clock) under SCHED_FIFO, if the OS allows it."""
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(10))  # type: ignore[attr-defined]
        log.info("streamer thread runs with real-time priority (SCHED_FIFO 10)")
    except (AttributeError, OSError) as exc:
        log.warning("no real-time priority for the streamer thread: %s", exc)


def _describe(tel: Any) -> str:
    raw = tel.raw
    args = f"(raw {raw.data[:40]!r})" if raw is not None else " ".join(map(_short, tel.args))
    return f"{tel.command} [{tel.dialect.value if tel.dialect else '?'}] {args}".rstrip()


def _short(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _join(clients: list[_Client]) -> None:
    """Wait for the clients' readers to end (their clean-up runs there)."""
    for c in clients:
        c.reader.join(timeout=5.0)


class FakeSensor:
    """An LMS100 emulator on TCP. ``ports``: the ports to listen on (0 = OS-picked; the actual
    numbers are in :attr:`ports` after :meth:`start`). All ports serve one device.

    ``source``: a :class:`~fakesensor.sources.ScanSource` (default: the ``office`` scene with
    ``seed``). ``dialect``: the device's EIHstCola setting at power-up (``"a"`` / ``"b"``).
    ``lenient``: answer each request in its own dialect. ``faults``: ``--fault`` specs (strings
    or parsed). ``frequency`` (Hz) / ``resolution`` (deg): the scan configuration at power-up.
    ``warmup`` / ``spinup`` / ``respin``: seconds from power-up to measuring, from LMCstartmeas
    (while stopped) to measuring, and after a new frequency / resolution; by default the device
    has been on for a while (no warm-up, no spin-up). ``first_scan_delay``: s by which the
    stream of a new subscriber is held back (default 0: the next scan). ``mirror_phase``: scans
    start at monotonic times ``mirror_phase + k / frequency`` s (default: where the mirror came
    up to speed, so two fake sensors started apart scan out of phase); ``mirror_drift``: ppm by
    which a revolution is longer than the period (default 0). ``latency``: sleep the
    real device's answer latencies (1.2-14 ms) before answering. ``realtime``: run the streamer
    thread under SCHED_FIFO (needs the privilege; less jitter on a busy host).
    """

    def __init__(
        self,
        *,
        host: str = "127.0.0.1",
        ports: Sequence[int] = (0,),
        dialect: str = "a",
        lenient: bool = False,
        source: ScanSource | None = None,
        faults: Sequence[str | FaultSpec] = (),
        frequency: float = 50.0,
        resolution: float = 0.5,
        seed: int = 0,
        warmup: float = 0.0,
        spinup: float = 0.0,
        respin: float = 2.0,
        first_scan_delay: float = 0.0,
        mirror_phase: float | None = None,
        mirror_drift: float = 0.0,
        latency: bool = False,
        realtime: bool = False,
        config: DeviceConfig | None = None,
    ) -> None:
        if not ports:
            raise ConfigError("the fake sensor needs at least one port")
        self.host = host
        self._requested_ports = tuple(int(p) for p in ports)
        self.ports: list[int] = []
        specs = tuple(parse_fault(f) if isinstance(f, str) else f for f in faults)
        self.faults = FaultPlan(specs, seed=seed)
        self.source = source if source is not None else SceneSource("office", seed=seed)
        self.config = config or DeviceConfig.from_options(
            dialect=dialect,
            lenient=lenient,
            frequency_hz=frequency,
            resolution_deg=resolution,
            warmup_s=warmup,
            spinup_s=spinup,
            respin_s=respin,
            first_scan_delay_s=first_scan_delay,
            mirror_phase_s=mirror_phase,
            mirror_drift_ppm=mirror_drift,
            seed=seed,
        )
        self.latency = latency
        self.realtime = realtime
        self.device = Device(self.config, self.source, self.faults, now=time.monotonic())
        self._lock = threading.Lock()
        self._accept_lock = threading.Lock()  # listeners and accepting vs a restart
        self._clients: set[_Client] = set()
        self._counters = dict.fromkeys(ServerStats.__dataclass_fields__, 0)
        self._listeners: list[socket.socket] = []
        self._stop = threading.Event()
        self._streamer_wake = threading.Event()
        self._sel: selectors.BaseSelector | None = None
        self._wake_r: socket.socket | None = None
        self._wake_w: socket.socket | None = None
        self._threads: list[threading.Thread] = []
        self._started_at = 0.0
        self._refuse_until = 0.0
        self._listening = False

    # -- lifecycle
    def __enter__(self) -> FakeSensor:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def port(self) -> int:
        """The first port served (after :meth:`start`)."""
        if not self.ports:
            raise ConfigError("the fake sensor is not started")
        return self.ports[0]

    @property
    def url(self) -> str:
        """``tcp://host:port`` of the first port, as ``scanseg serve --sensor`` takes it."""
        return f"tcp://{self.host}:{self.port}"

    @property
    def closed(self) -> bool:
        return self._stop.is_set()

    def reset(self) -> None:
        """Back to a fresh start on the same ports: every client dropped, the device as new
        (power-up configuration, nothing saved), counters and fault counts at zero."""
        with self._accept_lock:
            dropped = self._drop_clients()
        _join(dropped)
        self.faults = FaultPlan(self.faults.specs, seed=self.faults.seed)
        with self.device.lock:
            self.device.faults = self.faults
            self.device.factory_reset(time.monotonic())
        with self._lock:
            self._counters = dict.fromkeys(ServerStats.__dataclass_fields__, 0)
        self._started_at = time.monotonic()
        self._streamer_wake.set()

    def start(self) -> None:
        """Bind every port and start serving (ready at once: the first scan is made and encoded
        once before, so that first-use costs do not delay the first scan a client gets)."""
        self._warm_up()
        for port in self._requested_ports:
            self._listeners.append(self._bind(port))
        self.ports = [s.getsockname()[1] for s in self._listeners]
        self._listening = True
        self._started_at = time.monotonic()
        self._sel = selectors.DefaultSelector()
        self._wake_r, self._wake_w = socket.socketpair()
        self._wake_r.setblocking(False)
        self._sel.register(self._wake_r, selectors.EVENT_READ, None)
        for s in self._listeners:
            self._sel.register(s, selectors.EVENT_READ, s)
        self._threads = [
            threading.Thread(target=self._accept_loop, name="fs-accept", daemon=True),
            threading.Thread(target=self._stream_loop, name="fs-stream", daemon=True),
        ]
        for t in self._threads:
            t.start()
        log.info(
            "fake LMS100 on %s ports %s, dialect %s%s",
            self.host,
            ",".join(map(str, self.ports)),
            self.config.dialect.value,
            " (lenient)" if self.config.lenient else "",
        )

    def close(self) -> None:
        """Stop serving: close listeners and clients, join every thread."""
        if self._stop.is_set():
            return
        self._stop.set()
        self._streamer_wake.set()
        self._poke_acceptor()
        for t in self._threads:
            t.join(timeout=5.0)
        self._close_listeners()
        _join(self._drop_clients())
        if self._sel is not None:
            self._sel.close()
        for s in (self._wake_r, self._wake_w):
            if s is not None:
                s.close()

    def _warm_up(self) -> None:
        with self.device.lock:
            scan = self.device.sample_scan()
        encoder = ColaConnection(Role.DEVICE)
        for dialect in Dialect:
            encoder.send(answer("sSN", "LMDscandata", scan), dialect)

    def _bind(self, port: int) -> socket.socket:
        s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind((self.host, port))
        except OSError as exc:
            s.close()
            raise ConfigError(f"cannot listen on {self.host}:{port}: {exc.strerror}") from exc
        s.listen(16)
        s.setblocking(False)
        return s

    def _close_listeners(self) -> None:
        for s in self._listeners:
            if self._sel is not None:
                with contextlib.suppress(KeyError, ValueError):
                    self._sel.unregister(s)
            s.close()
        self._listeners = []
        self._listening = False

    def _reopen_listeners(self) -> None:
        for port in self.ports:
            s = self._bind(port)
            self._listeners.append(s)
            assert self._sel is not None
            self._sel.register(s, selectors.EVENT_READ, s)
        self._listening = True
        log.info("listening again on %s", ",".join(map(str, self.ports)))

    def _poke_acceptor(self) -> None:
        if self._wake_w is not None:
            with contextlib.suppress(OSError):
                self._wake_w.send(b"x")

    # -- accepting
    def _refuse_window(self, now: float) -> tuple[float, bool]:
        """The end of the refusal window ``now`` lies in (0 if none), and whether a ``refuse``
        fault's window is among them (not only a restart's down time)."""
        end = self._refuse_until if now < self._refuse_until else 0.0
        in_fault = False
        for at, seconds in self.faults.refusals():
            start = self._started_at + at
            if start <= now < start + seconds:
                end, in_fault = max(end, start + seconds), True
        return end, in_fault

    def _accept_loop(self) -> None:
        assert self._sel is not None
        refusing_noted = False
        while not self._stop.is_set():
            now = time.monotonic()
            end, in_fault = self._refuse_window(now)
            with self._accept_lock:
                if end and self._listening:
                    log.info("refusing connections for %.2f s", end - now)
                    self._close_listeners()
                    if not refusing_noted and in_fault:
                        self.faults.note_refusal()
                        refusing_noted = True
                elif not end and not self._listening:
                    self._reopen_listeners()
                    refusing_noted = False
            if end:
                timeout = min(0.5, max(0.0, end - now))
            else:  # until the next refusal window begins
                starts = (self._started_at + at for at, _ in self.faults.refusals())
                timeout = min([0.5, *(s - now for s in starts if s > now)])
            for key, _ in self._sel.select(timeout):
                if key.data is None:
                    with contextlib.suppress(OSError):
                        self._wake_r.recv(4096)  # type: ignore[union-attr]
                    continue
                lsock: socket.socket = key.data
                with self._accept_lock:  # not while a restart closes the ports
                    if lsock.fileno() < 0:
                        continue
                    try:
                        sock, addr = lsock.accept()
                    except OSError:
                        continue
                    self._serve(sock, addr, lsock.getsockname()[1])

    def _serve(self, sock: socket.socket, addr: Any, local_port: int) -> None:
        sock.setblocking(True)
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        peer = f"{addr[0]}:{addr[1]}->{local_port}"
        with self.device.lock:
            client = _Client(self, sock, peer)
        with self._lock:
            self._clients.add(client)
            self._counters["connections"] += 1
        log.info("client %s: connected", peer)
        client.start()

    def _drop_clients(self) -> list[_Client]:
        """Shut every client down (without waiting); the clients dropped."""
        with self._lock:
            clients = list(self._clients)
        for c in clients:
            c.shutdown()
        return clients

    # -- streaming
    def _stream_loop(self) -> None:
        if self.realtime:
            _realtime_priority()
        encoder = ColaConnection(Role.DEVICE)
        while not self._stop.is_set():
            now = time.monotonic()
            with self.device.lock:
                need = self.device.frame_needed(now)
            if need is not None:  # ray cast / look up the next frame before its deadline
                try:
                    frame = self.source.frame(*need)
                except Exception:
                    log.exception("scan source failed")
                    self._stop.wait(0.1)
                    continue
                with self.device.lock:
                    self.device.store_frame(need, frame)
                now = time.monotonic()
            with self.device.lock:
                due = self.device.next_wakeup(now)
            if due is None or due > now:
                self._streamer_wake.clear()
                wait = 0.5 if due is None else min(0.5, due - now)
                self._streamer_wake.wait(wait)
                continue
            try:
                with self.device.lock:
                    result = self.device.tick(now)
            except Exception:  # never let the device clock die; the next tick tries again
                log.exception("device tick failed")
                self._stop.wait(0.1)
                continue
            self._count("scans_produced", result.scans_produced)
            for delivery in result.deliveries:
                data = encoder.send(delivery.telegram, delivery.dialect)
                for session in delivery.sessions:
                    client = session.transport
                    if client is not None:
                        client.enqueue(
                            data, is_scan=delivery.is_scan, binary=delivery.dialect is Dialect.B
                        )
            if result.restart is not None:
                self._restart(result.restart)

    def _restart(self, down: float) -> None:
        """A power cycle: the ports close, the device reboots, every client is dropped; the
        acceptor reopens the ports ``down`` s later and the device boots (warm-up) from then."""
        log.info("device restart (fault): dropping clients, down for %.2f s", down)
        with self._accept_lock:  # no connection can slip in between
            self._refuse_until = time.monotonic() + down
            if self._listening:
                self._close_listeners()
            with self.device.lock:
                self.device.reboot(self._refuse_until)
            dropped = self._drop_clients()
        self._poke_acceptor()
        _join(dropped)
        self._count("restarts")

    # -- queries
    def _count(self, key: str, n: int = 1) -> None:
        with self._lock:
            self._counters[key] += n

    def stats(self) -> ServerStats:
        with self._lock:
            counters = dict(self._counters)
            counters["clients"] = len(self._clients)
            counters["refused"] = self.faults.fired("refuse")
        return ServerStats(**counters)

    def truth(self, scan_counter: int) -> Any:
        """The ground truth (``SyntheticScan``) of the emitted scan with this scan counter in the
        current measurement run, or ``None``."""
        with self.device.lock:
            return self.device.truth(scan_counter)

    def wait_for(self, predicate: Callable[[], bool], timeout: float = 5.0) -> bool:
        """Poll ``predicate`` every 5 ms until true or ``timeout`` s; returns its last value."""
        deadline = time.monotonic() + timeout
        while True:
            if predicate():
                return True
            if time.monotonic() >= deadline:
                return False
            time.sleep(0.005)
