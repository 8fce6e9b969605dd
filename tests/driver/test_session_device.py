"""A scripted LMS1xx for the driver tests: the codec's DEVICE role behind a loopback TCP server.

Not the fake sensor (fakesensor/ is the full emulator); this one is small and every reaction can
be scripted per request name, so each error path of the driver can be forced exactly:
``silent`` (no answer), ``sfa`` (an error code), ``delay`` (a slow answer), ``close`` (the
connection drops instead of the answer), ``half`` (half the answer, then the drop: a disconnect in
the middle of a telegram), ``garbage`` (noise before the answer), ``stale`` (an unrelated answer
first). Streaming faults: stop sending scans, drop mid-scan, restart the device (counters and
clock reset), leave out scans (lost scans: ``silence_after`` + ``silence_count``).
"""

from __future__ import annotations

import contextlib
import socket
import threading
import time
from dataclasses import dataclass, field

import numpy as np

from driver.cola import ColaConnection, Dialect, ProtocolIssue, Role, Telegram, answer, sopas_error
from driver.session import password_hash

VALID_CONFIGS = frozenset({(2500, 2500), (2500, 5000), (5000, 5000)})
START_ANGLE = -450000
STOP_ANGLE = 2250000


@dataclass
class Fault:
    """What to do to a request (by name); ``times`` = how many requests it hits (None: all)."""

    kind: str  # silent | sfa | delay | close | half | garbage | stale | answer
    value: object = None
    times: int | None = None
    skip: int = 0  # let this many matching requests through first


@dataclass
class Model:
    """The device state (one device, shared by its connections)."""

    dialect: Dialect = Dialect.A
    password: str = "client"
    frequency: int = 5000
    resolution: int = 5000
    out_start: int = START_ANGLE
    out_stop: int = STOP_ANGLE
    datacfg: tuple[int, ...] = (1, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 1)
    ready_delay_s: float = 0.0
    scancfg_status: int | None = None  # force an mLMPsetscancfg status
    serial_number: int = 18090362
    device_us_base: int = 1_948_810_585
    boot: float = field(default_factory=time.monotonic)
    counter_offset: int = 0
    telegram_counter: int = 63336
    measuring: bool = True
    ready_at: float = 0.0
    saved: bool = False
    stopped_meas: int = 0
    restarts: int = 0
    answer_with_event: bool = False  # an sSN scan before every answer (interleaving)

    @property
    def period_s(self) -> float:
        return 100.0 / self.frequency

    def index_now(self) -> int:
        """Scans measured since boot (the scan clock runs at the scan frequency)."""
        return int((time.monotonic() - self.boot) / self.period_s)

    def scan_counter(self, index: int) -> int:
        return (index + self.counter_offset) & 0xFFFF

    def device_us(self, index: int) -> int:
        jitter = (index * 7919) % 341 - 170  # +-170 us, as on the LMS111
        us = self.device_us_base + round(index * self.period_s * 1e6) + jitter
        return us & 0xFFFFFFFF


class _Conn:
    def __init__(self, dev: ScriptedDevice, sock: socket.socket) -> None:
        self.dev = dev
        self.sock = sock
        self.codec = ColaConnection(Role.DEVICE)
        self.level = 0
        self.subscribed = False
        self.wlock = threading.Lock()
        self.closed = threading.Event()
        self.streamer: threading.Thread | None = None

    # output
    def send_bytes(self, data: bytes) -> None:
        with self.wlock:
            if self.closed.is_set():
                return
            try:
                self.sock.sendall(data)
            except OSError:
                self.close()

    def send(self, tel: Telegram, dialect: Dialect | None = None) -> None:
        self.send_bytes(self.codec.send(tel, dialect or self.dev.model.dialect))

    def close(self) -> None:
        if self.closed.is_set():
            return
        self.closed.set()
        with contextlib.suppress(OSError):
            self.sock.shutdown(socket.SHUT_RDWR)
        with contextlib.suppress(OSError):
            self.sock.close()

    # input
    def serve(self) -> None:
        try:
            while not self.closed.is_set() and not self.dev.stopping.is_set():
                try:
                    data = self.sock.recv(65536)
                except TimeoutError:
                    continue
                except OSError:
                    break
                if not data:
                    break
                self.codec.receive_data(data)
                for ev in self.codec.events():
                    if isinstance(ev, ProtocolIssue):
                        self.dev.issues.append(ev)
                        continue
                    self.handle(ev)
        finally:
            self.subscribed = False
            self.close()
            if self.streamer is not None and self.streamer is not threading.current_thread():
                self.streamer.join(5)

    def handle(self, req: Telegram) -> None:
        dev, m = self.dev, self.dev.model
        dev.requests.append(req)
        if req.dialect is not m.dialect:
            return  # a real device ignores the other dialect
        fault = dev.take_fault(req)
        reply = self.reply(req)
        if fault is not None:
            kind = fault.kind
            if kind == "silent":
                return
            if kind == "sfa":
                reply = sopas_error(int(fault.value or 3))
            elif kind == "delay":
                time.sleep(float(fault.value))
            elif kind == "close":
                self.close()
                return
            elif kind == "half":
                data = self.codec.send(reply, m.dialect) if reply else b"\x02\x02\x02\x02"
                self.send_bytes(data[: max(1, len(data) // 2)])
                time.sleep(0.02)
                self.close()
                return
            elif kind == "garbage":
                self.send_bytes(b"\x00\x13garbage!\x7f\x03\x03")
            elif kind == "stale":
                self.send(answer("sRA", "ODoprh", 0x456))
            elif kind == "answer":
                reply = fault.value  # a scripted answer
        if reply is None:
            return
        if m.answer_with_event and self.subscribed:
            self.send(answer("sSN", "LMDscandata", dev.make_scan(m.index_now())))
        self.send(reply)

    def reply(self, req: Telegram) -> Telegram | None:
        dev, m = self.dev, self.dev.model
        k, name, a = req.kind, req.name, req.args
        if k == "sRN" and name == "SCdevicestate":
            if self.level:
                return answer("sRA", name, 0)
            ready = m.measuring and time.monotonic() >= m.ready_at
            return answer("sRA", name, 1 if ready else 0)
        if k == "sMN" and name == "SetAccessMode":
            ok = a[0] == 3 and a[1] == password_hash(m.password)
            self.level = 3 if ok else 0
            return answer("sAN", name, 1 if ok else 0)
        if k == "sWN" and name == "EIHstCola":
            if self.level < 3:
                return sopas_error(10)
            m.dialect = Dialect.B if a[0] else Dialect.A
            return answer("sWA", name)
        if k == "sRN" and name == "DeviceIdent":
            return answer("sRA", name, "LMS10x_FieldEval", "V1.36-21.10.2010")
        if k == "sRN" and name == "FirmwareVersion":
            return answer("sRA", name, "V1.80.2  ")
        if k == "sRN" and name == "LMPscancfg":
            return answer("sRA", name, m.frequency, 1, m.resolution, START_ANGLE, STOP_ANGLE)
        if k == "sMN" and name == "mLMPsetscancfg":
            if self.level < 3:
                return sopas_error(1)
            f, res = int(a[0]), int(a[2])
            status = m.scancfg_status
            if status is None:
                status = 0 if (f, res) in VALID_CONFIGS else (3 if f == 5000 else 2)
            if status == 0:
                dev.config_writes.append((f, res))
                m.frequency, m.resolution = f, res
                m.ready_at = time.monotonic() + m.ready_delay_s
            return answer("sAN", name, status, m.frequency, 1, m.resolution, a[3], a[4])
        if k == "sRN" and name == "LMPoutputRange":
            return answer("sRA", name, 1, m.resolution, m.out_start, m.out_stop)
        if k == "sWN" and name == "LMPoutputRange":
            if self.level < 3:
                return sopas_error(10)
            m.out_start, m.out_stop = int(a[2]), int(a[3])
            return answer("sWA", name)
        if k == "sWN" and name == "LMDscandatacfg":
            if self.level < 3:
                return sopas_error(10)
            m.datacfg = tuple(int(v) for v in a)
            return answer("sWA", name)
        if k == "sRN" and name == "LMDscandatacfg":
            return answer("sRA", name, *m.datacfg)
        if k == "sMN" and name == "mEEwriteall":
            m.saved = True
            return answer("sAN", name, 1)
        if k == "sMN" and name == "LMCstartmeas":
            if self.level < 3:
                return sopas_error(1)
            if not m.measuring:
                m.ready_at = time.monotonic() + m.ready_delay_s
            m.measuring = True
            return answer("sAN", name, 0)
        if k == "sMN" and name == "LMCstopmeas":
            if self.level < 3:
                return sopas_error(1)
            m.measuring = False
            m.stopped_meas += 1
            return answer("sAN", name, 0)
        if k == "sMN" and name == "Run":
            self.level = 0
            return answer("sAN", name, 1)
        if k == "sEN" and name == "LMDscandata":
            on = bool(a[0])
            was = self.subscribed
            self.subscribed = on
            if on and not was:
                self.streamer = threading.Thread(target=self.stream, daemon=True)
                self.streamer.start()  # it waits first_scan_delay_s: the sEA goes out first
            return answer("sEA", name, int(on))
        if k == "sRN" and name == "LMDscandata":
            return answer("sRA", name, dev.make_scan(m.index_now()))
        return sopas_error(3 if k == "sRN" else 2)

    def stream(self) -> None:
        dev, m = self.dev, self.dev.model
        time.sleep(dev.first_scan_delay_s)
        index = m.index_now()
        while self.subscribed and not self.closed.is_set() and not dev.stopping.is_set():
            index += 1
            boot = m.boot
            delay = boot + index * m.period_s - time.monotonic()
            if delay > 0 and self.closed.wait(delay):
                return
            if m.boot != boot:  # restarted meanwhile
                index = m.index_now()
                continue
            if not (self.subscribed and m.measuring) or index % max(1, m.datacfg[11]):
                continue
            dev.scans_sent += 1
            n = dev.scans_sent
            if dev.silence_after is not None and dev.silence_after < n <= (
                dev.silence_after + dev.silence_count
            ):
                continue
            if dev.restart_after is not None and n == dev.restart_after:
                dev.restart_after = None
                dev.restart(drop=dev.restart_drops)
                if dev.restart_drops:
                    return
                index = m.index_now()
                continue
            tel = answer("sSN", "LMDscandata", dev.make_scan(index))
            if dev.cut_scan_after is not None and n == dev.cut_scan_after:
                dev.cut_scan_after = None
                data = self.codec.send(tel, m.dialect)
                self.send_bytes(data[: len(data) // 2])
                time.sleep(0.02)
                self.close()
                return
            if dev.corrupt_every and n % dev.corrupt_every == 0:
                data = bytearray(self.codec.send(tel, m.dialect))
                # CoLa-B: the XOR no longer fits; CoLa-A: a control byte breaks the framing
                mid = len(data) // 2
                data[mid] = data[mid] ^ 0x55 if m.dialect is Dialect.B else 1
                self.send_bytes(bytes(data))
                continue
            self.send(tel)


class ScriptedDevice:
    """A scripted LMS1xx on 127.0.0.1 (OS-picked port); ``with ScriptedDevice() as dev:``."""

    def __init__(self, **model: object) -> None:
        self.model = Model(**model)  # type: ignore[arg-type]
        self.faults: dict[str, list[Fault]] = {}
        self.requests: list[Telegram] = []
        self.issues: list[ProtocolIssue] = []
        self.config_writes: list[tuple[int, int]] = []
        self.connections = 0
        self.scans_sent = 0
        self.first_scan_delay_s = 0.02
        self.silence_after: int | None = None
        self.silence_count = 1 << 30
        self.restart_drops = True
        self.cut_scan_after: int | None = None
        self.restart_after: int | None = None
        self.corrupt_every = 0
        self.refuse = False
        self.stopping = threading.Event()
        self._conns: list[_Conn] = []
        self._threads: list[threading.Thread] = []
        self._lock = threading.Lock()
        self.listener = socket.create_server(("127.0.0.1", 0))
        self.port = self.listener.getsockname()[1]
        self.url = f"tcp://127.0.0.1:{self.port}"

    # scripting
    def fault(self, name: str, kind: str, value: object = None, *, times=None, skip=0) -> None:
        self.faults.setdefault(name, []).append(Fault(kind, value, times, skip))

    def take_fault(self, req: Telegram) -> Fault | None:
        with self._lock:
            for key in (req.command, req.name):
                for f in self.faults.get(key, []):
                    if f.skip > 0:
                        f.skip -= 1
                        continue
                    if f.times is None or f.times > 0:
                        if f.times is not None:
                            f.times -= 1
                        return f
        return None

    def commands(self) -> list[str]:
        return [r.command for r in self.requests]

    def make_scan(self, index: int):
        from driver.cola.scandata import Channel, ScanData

        m = self.model
        m.telegram_counter = (m.telegram_counter + 1) & 0xFFFF
        res = m.resolution
        i0 = (m.out_start - START_ANGLE) // res
        i1 = (m.out_stop - START_ANGLE) // res
        n = i1 - i0 + 1
        idx = np.arange(n)
        dist = (1000 + (idx * 7) % 3000).astype(np.uint16)
        dist[::50] = 0  # no echo
        dist.setflags(write=False)
        start_angle = START_ANGLE + i0 * res
        ch16 = [Channel("DIST1", 1.0, 0.0, start_angle, res, dist, 16)]
        ch8 = []
        cfg = m.datacfg
        if cfg[2]:
            rssi = (idx % 200).astype(np.uint16)
            rssi.setflags(write=False)
            if cfg[3]:
                ch16.append(Channel("RSSI1", 1.0, 0.0, start_angle, res, rssi, 16))
            else:
                r8 = rssi.astype(np.uint8)
                r8.setflags(write=False)
                ch8.append(Channel("RSSI1", 1.0, 0.0, start_angle, res, r8, 8))
        start_us = m.device_us(index)
        return ScanData(
            version=1,
            device_number=1,
            serial_number=m.serial_number,
            device_status=(0, 0),
            telegram_counter=m.telegram_counter,
            scan_counter=m.scan_counter(index),
            time_since_startup_us=start_us,
            time_of_transmission_us=(start_us + 3200) & 0xFFFFFFFF,
            inputs=(0, 0),
            outputs=(0, 0),
            reserved=0,
            scan_frequency=m.frequency,
            measurement_frequency=m.frequency * (3600000 // res) // 10000,
            encoders=(),
            channels16=tuple(ch16),
            channels8=tuple(ch8),
            position=None,
            device_name=None,
            comment=None,
            timestamp=None,
            event=None,
        )

    def restart(self, *, drop: bool = True) -> None:
        """Power cycle: counters and the device clock start over; ``drop``: connections too."""
        m = self.model
        m.restarts += 1
        m.counter_offset = 0
        m.device_us_base = 3_000_000
        m.boot = time.monotonic()
        if drop:
            for c in list(self._conns):
                c.close()

    # lifecycle
    def __enter__(self) -> ScriptedDevice:
        self.listener.settimeout(0.05)
        th = threading.Thread(target=self._accept_loop, daemon=True)
        th.start()
        self._threads.append(th)
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _accept_loop(self) -> None:
        while not self.stopping.is_set():
            try:
                sock, _ = self.listener.accept()
            except TimeoutError:
                continue
            except OSError:
                return
            if self.refuse:
                sock.close()
                continue
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            sock.settimeout(0.05)  # before the thread starts: close() may come at any moment
            self.connections += 1
            conn = _Conn(self, sock)
            self._conns.append(conn)
            th = threading.Thread(target=conn.serve, daemon=True)
            th.start()
            self._threads.append(th)

    def close(self) -> None:
        self.stopping.set()
        for c in list(self._conns):
            c.close()
        for th in self._threads:
            th.join(5)
        for c in self._conns:
            if c.streamer is not None and c.streamer.ident is not None:
                c.streamer.join(5)
        self.listener.close()
