"""The LMS1xx CoLa session over a transport: requests and answers, events, and the start-up steps.

Two layers:

* :class:`ColaChannel` runs the codec's CLIENT role over a :class:`~driver.transport.Transport`:
  one request outstanding at a time, answers matched by *name* (any of ``sRA sWA sAN sEA``, or an
  ``sFA``, completes the outstanding request; cola-lms1xx.md 8.2), ``sSN`` events queued while a
  request waits, late or mismatched answers logged and dropped, a timeout per request
  (:class:`~driver.errors.ColaTimeoutError`), ``sFA`` raised as :class:`~driver.errors.SopasError`.
* :class:`Lms100Session` holds the steps of cola-lms1xx.md 8.3: dialect probe (and the optional
  EIHstCola switch), login (SetAccessMode level 3), identity, configuration, LMCstartmeas, Run,
  waiting for SCdevicestate 1, subscribing or polling LMDscandata, and the clean stop.

Nothing here sleeps on a wall clock except the readiness poll; ``clock`` (monotonic seconds) and
``wall`` (epoch seconds, for receive stamps) are injectable.
"""

from __future__ import annotations

import hashlib
import logging
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

from driver.cola import (
    EOF,
    NEED_DATA,
    ColaConnection,
    Dialect,
    ProtocolIssue,
    Role,
    Telegram,
    request_event,
    request_method,
    request_read,
    request_write,
)
from driver.cola.telegram import ANSWER_KIND
from driver.errors import (
    AccessDeniedError,
    ColaTimeoutError,
    ConfigurationRejectedError,
    DeviceError,
    LocalProtocolError,
    SopasError,
    TransportClosedError,
)
from driver.transport import Transport

log = logging.getLogger(__name__)

#: answer kinds that can complete a request (matched on the name)
ANSWER_KINDS = frozenset(ANSWER_KIND.values())
#: mLMPsetscancfg status codes (cola-lms1xx.md 3.2)
SCANCFG_STATUS = {
    0: "OK",
    1: "frequency invalid",
    2: "resolution invalid",
    3: "frequency and resolution invalid",
    4: "scan area invalid",
    5: "other error",
}
#: SCdevicestate values (cola-lms1xx.md 3.9)
DEVICE_STATES = {0: "busy or logged in", 1: "ready", 2: "error"}
#: sFA codes that mean "this value is not acceptable" (a rejection, not a transient failure)
VALUE_REJECTED_CODES = frozenset({4, 5, 9, 14, 16, 17})
#: Largest single read from the transport (bytes).
READ_CHUNK = 65536
#: Longest a single blocking read lasts, so that a stop request is seen quickly (s).
MAX_READ_SLICE = 0.1


def password_hash(password: str) -> int:
    """SetAccessMode hash of ``password``: MD5, XOR-folded to 4 bytes, byte order reversed.

    ``password_hash("client") == 0xF4724744`` (cola-lms1xx.md 3.1).
    """
    d = hashlib.md5(password.encode("utf-8")).digest()
    folded = bytes(d[i] ^ d[i + 4] ^ d[i + 8] ^ d[i + 12] for i in range(4))
    return int.from_bytes(folded[::-1], "big")


@dataclass
class ChannelStats:
    """Counters of one :class:`ColaChannel` (cumulative while it lives)."""

    timeouts: int = 0
    sopas_errors: int = 0
    protocol_issues: int = 0
    late_answers: int = 0


#: a receive hook: (telegram or issue, host receive time in epoch seconds)
TelegramHook = Callable[[Telegram | ProtocolIssue, float], None]
#: a byte hook: (direction "rx" | "tx", bytes, host time in epoch seconds)
BytesHook = Callable[[str, bytes, float], None]


class ColaChannel:
    """Requests and events over one open transport in one dialect (not thread-safe).

    ``on_telegram`` sees every received telegram and protocol issue with its receive time;
    ``on_bytes`` every chunk read and written. ``stop_event``, when set, makes waits return early
    (a pending request then raises :class:`ColaTimeoutError` saying it was stopped).
    """

    def __init__(
        self,
        transport: Transport,
        dialect: Dialect,
        *,
        request_timeout_s: float = 1.0,
        stop_event: threading.Event | None = None,
        on_telegram: TelegramHook | None = None,
        on_bytes: BytesHook | None = None,
        clock: Callable[[], float] = time.monotonic,
        wall: Callable[[], float] = time.time,
    ) -> None:
        self.transport = transport
        self.dialect = dialect
        self.request_timeout_s = request_timeout_s
        self.stop_event = stop_event
        self.on_telegram = on_telegram
        self.on_bytes = on_bytes
        self.clock = clock
        self.wall = wall
        self.conn = ColaConnection(Role.CLIENT)
        self.stats = ChannelStats()
        #: received events (sSN ...): (telegram, receive time epoch s, (read done, parse
        #: start, parse done) perf_counter s), oldest first
        self.events: deque[tuple[Telegram, float, tuple[float, float, float]]] = deque()
        #: the perf_counter times (read done, parse start, parse done) of the event that
        #: :meth:`next_event` returned last (how long the bytes waited and the codec took)
        self.last_event_timing = (0.0, 0.0, 0.0)
        self._outstanding: Telegram | None = None
        self._answer: Telegram | None = None
        self._answer_time = 0.0
        self._closed_error: TransportClosedError | None = None
        self._issue_log_at = 0.0
        self._issues_unlogged = 0

    # --- I/O ------------------------------------------------------------------------------

    def send(self, telegram: Telegram) -> None:
        """Write one telegram in the channel's dialect (no answer expected or awaited)."""
        data = self.conn.send(telegram, self.dialect)
        if self.on_bytes is not None:
            self.on_bytes("tx", data, self.wall())
        self.transport.write(data)

    def pump(self, timeout: float) -> bool:
        """Read once (waiting up to ``timeout`` s) and dispatch what arrived; True if bytes came.

        Raises :class:`TransportClosedError` once the peer closed and every complete telegram
        before the close has been dispatched.
        """
        if self._closed_error is not None:
            raise self._closed_error
        try:
            data = self.transport.read(READ_CHUNK, max(0.0, min(timeout, MAX_READ_SLICE)))
        except TransportClosedError as exc:
            self.conn.receive_data(b"")
            self._dispatch(self.wall(), time.perf_counter())
            self._closed_error = exc
            raise
        if not data:
            return False
        now = self.wall()
        t_read = time.perf_counter()
        if self.on_bytes is not None:
            self.on_bytes("rx", data, now)
        self.conn.receive_data(data)
        self._dispatch(now, t_read)
        return True

    def _dispatch(self, now: float, t_read: float) -> None:
        nxt = self.conn.next_event  # (not conn.events(): no generator per read)
        pc = time.perf_counter
        while True:
            t_parse = pc()
            ev = nxt()
            if ev is NEED_DATA or ev is EOF:
                return
            assert isinstance(ev, (Telegram, ProtocolIssue))
            if self.on_telegram is not None:
                self.on_telegram(ev, now)
            if isinstance(ev, ProtocolIssue):
                self.stats.protocol_issues += 1
                self._log_issue(ev)
                continue
            if ev.kind == "sSN":
                self.events.append((ev, now, (t_read, t_parse, pc())))
                continue
            req = self._outstanding
            if (
                req is not None
                and self._answer is None
                and (ev.kind == "sFA" or (ev.kind in ANSWER_KINDS and ev.name == req.name))
            ):
                if ev.kind != "sFA" and ev.kind != ANSWER_KIND.get(req.kind):
                    log.info("%s answered with %s (accepted: same name)", req.command, ev.kind)
                self._answer = ev
                self._answer_time = now
                continue
            self.stats.late_answers += 1
            log.warning(
                "dropped %s (%s)",
                ev.command,
                f"waiting for {req.command}" if req is not None else "no request outstanding",
            )

    def _log_issue(self, ev: ProtocolIssue) -> None:
        """A warning per corrupt stretch, at most one per second (a noisy line would flood)."""
        now = self.clock()
        if now < self._issue_log_at:
            self._issues_unlogged += 1
            return
        n = self._issues_unlogged
        more = f" (+{n} more since the last report)" if n else ""
        log.warning(
            "corrupt data from the sensor at byte %d (%d bytes skipped): %s%s",
            ev.offset,
            ev.length,
            ev.error,
            more,
        )
        self._issues_unlogged = 0
        self._issue_log_at = now + 1.0

    # --- requests ---------------------------------------------------------------------------

    def request(
        self, telegram: Telegram, timeout: float | None = None, *, count_timeout: bool = True
    ) -> Telegram:
        """Send ``telegram`` and return its answer (``sSN`` events meanwhile are queued).

        Raises :class:`ColaTimeoutError` if no answer came within ``timeout`` s (default: the
        channel's request timeout) and :class:`SopasError` for an ``sFA``.
        """
        limit = self.request_timeout_s if timeout is None else timeout
        self.start_request(telegram)
        try:
            deadline = self.clock() + limit
            while self._answer is None:
                if self.stop_event is not None and self.stop_event.is_set():
                    raise ColaTimeoutError(f"{telegram.command}: stopped while waiting")
                left = deadline - self.clock()
                if left <= 0:
                    self.stats.timeouts += int(count_timeout)
                    raise ColaTimeoutError(
                        f"no answer to {telegram.command} within {limit:g} s "
                        f"(CoLa-{self.dialect.value})"
                    )
                self.pump(left)
            ans = self._answer
        finally:
            self.abandon_request()
        if ans.kind == "sFA":
            self.stats.sopas_errors += 1
            raise _sopas_error(ans, telegram.command)
        return ans

    def start_request(self, telegram: Telegram) -> None:
        """Send ``telegram`` without waiting: its answer is caught by later reads (while
        scans stream on) and handed out by :meth:`take_answer`; :meth:`abandon_request` gives
        up on it (an answer after that counts as late)."""
        if self._outstanding is not None:
            raise LocalProtocolError(
                f"{telegram.command}: {self._outstanding.command} is still outstanding"
            )
        self._outstanding = telegram
        self._answer = None
        try:
            self.send(telegram)
        except BaseException:
            self._outstanding = None
            raise

    def take_answer(self) -> Telegram | None:
        """The answer to the request of :meth:`start_request` once it came (``sFA`` included),
        which ends that request; None while it has not."""
        ans = self._answer
        if ans is None or self._outstanding is None:
            return None
        self.abandon_request()
        if ans.kind == "sFA":
            self.stats.sopas_errors += 1
        return ans

    def abandon_request(self) -> None:
        """Stop waiting for the request of :meth:`start_request` (the caller counts it)."""
        self._outstanding = None
        self._answer = None

    @property
    def outstanding(self) -> Telegram | None:
        """The request waiting for its answer, if any."""
        return self._outstanding

    @property
    def answer_time(self) -> float:
        """Host receive time (epoch s) of the last answer returned by :meth:`request`."""
        return self._answer_time

    def next_event(self, timeout: float) -> tuple[Telegram, float] | None:
        """The oldest queued event and its receive time, reading up to ``timeout`` s for one;
        None if none came. Its codec timing goes to :attr:`last_event_timing`."""
        events = self.events
        if not events:
            deadline = self.clock() + timeout
            while True:
                if self.stop_event is not None and self.stop_event.is_set():
                    return None
                left = deadline - self.clock()
                self.pump(max(left, 0.0))
                if events:
                    break
                if left <= 0:
                    return None
        ev, now, self.last_event_timing = events.popleft()
        return ev, now


# --- the LMS1xx steps ------------------------------------------------------------------------


@dataclass(frozen=True)
class ScanConfig:
    """``LMPscancfg`` / ``mLMPsetscancfg``: frequency in 1/100 Hz, angles in 1/10000 deg."""

    frequency: int
    resolution: int
    start_angle: int
    stop_angle: int

    @property
    def frequency_hz(self) -> float:
        return self.frequency / 100.0

    @property
    def resolution_deg(self) -> float:
        return self.resolution / 10000.0


@dataclass(frozen=True)
class OutputRange:
    """``LMPoutputRange``: resolution and device angles in 1/10000 deg."""

    resolution: int
    start_angle: int
    stop_angle: int

    @property
    def degrees(self) -> tuple[float, float]:
        return self.start_angle / 10000.0, self.stop_angle / 10000.0


@dataclass(frozen=True)
class ScanDataConfig:
    """``LMDscandatacfg`` (cola-lms1xx.md 3.4): what each scan carries, every n-th scan."""

    output_channel: int = 1  # bitmask: 1 first echo
    remission: bool = False
    remission_16bit: bool = False
    unit: int = 0
    encoder: int = 0
    position: bool = False
    device_name: bool = False
    comment: bool = False
    time: bool = False
    output_interval: int = 1

    def args(self) -> tuple[int, ...]:
        return (
            self.output_channel & 0xFF,
            (self.output_channel >> 8) & 0xFF,
            int(self.remission),
            int(self.remission_16bit),
            self.unit,
            self.encoder & 0xFF,
            (self.encoder >> 8) & 0xFF,
            int(self.position),
            int(self.device_name),
            int(self.comment),
            int(self.time),
            self.output_interval,
        )


def _scan_config(args: tuple, what: str) -> ScanConfig:
    # (frequency, sectors, [resolution, start, stop] * sectors)
    if len(args) < 5 or int(args[1]) < 1:
        raise DeviceError(f"{what}: no scan sector in {args!r}")
    if int(args[1]) > 1:
        log.info("%s reports %d sectors; using the first", what, int(args[1]))
    return ScanConfig(int(args[0]), int(args[2]), int(args[3]), int(args[4]))


def _sopas_error(ans: Telegram, command: str) -> SopasError:
    """The :class:`SopasError` of the ``sFA`` answer ``ans`` to ``command``."""
    code = ans.error_code if ans.error_code is not None else -1
    return SopasError(code, ans.error_name or "unknown", command)


def _text(value: object) -> str:
    if isinstance(value, bytes):
        value = value.decode("latin-1")
    return str(value).strip()


#: STlms status codes (cola-lms1xx.md 3.8); 7 is the only one a measuring device reports
STLMS_STATES = {
    0: "undefined",
    1: "initialisation",
    2: "configuration",
    3: "idle",
    4: "rotated",
    5: "in preparation",
    6: "ready",
    7: "ready for measurement",
}


@dataclass(frozen=True)
class DeviceStatus:
    """An STlms answer: ``state`` 0..7 (7: measuring), ``temperature_ok`` (the flag is 0:
    within the operating range), the device's clock as it sent it (``time`` "hh:mm:ss",
    ``date`` "dd.mm.yy[yy]") and the three values of unknown meaning that follow (open
    question 2 of cola-lms1xx.md)."""

    state: int
    temperature_ok: bool
    time: str
    date: str
    extra: tuple[int, ...] = ()

    @property
    def state_name(self) -> str:
        return STLMS_STATES.get(self.state, "unknown")

    @classmethod
    def from_answer(cls, ans: Telegram) -> DeviceStatus:
        """From ``sRA STlms``; :class:`DeviceError` for anything else (an ``sFA`` included)."""
        if ans.kind == "sFA":
            raise _sopas_error(ans, "sRN STlms")
        a = ans.args
        if ans.name != "STlms" or len(a) < 4 or not isinstance(a[0], int):
            raise DeviceError(f"not an STlms answer: {ans.command} {a!r}")
        extra = tuple(int(x) for x in a[4:] if isinstance(x, int))
        return cls(int(a[0]), int(a[1]) == 0, _text(a[2]), _text(a[3]), extra)


class Lms100Session:
    """The LMS1xx start-up and stop steps (cola-lms1xx.md 5 and 8.3) on one :class:`ColaChannel`."""

    def __init__(self, channel: ColaChannel) -> None:
        self.ch = channel

    @property
    def dialect(self) -> Dialect:
        return self.ch.dialect

    # dialect ------------------------------------------------------------------------------

    def probe_dialect(self, order: tuple[Dialect, ...], timeout: float) -> tuple[Dialect, int]:
        """Ask ``sRN SCdevicestate`` in each dialect of ``order``; the one that answers wins.

        Returns (dialect, device state). The answer's own dialect decides, so a slow answer to
        an earlier probe still tells the truth. Raises :class:`ColaTimeoutError` if none answers.
        """
        codec = self.ch.conn
        before = codec.stats.garbage_bytes
        for dialect in order:
            self.ch.dialect = dialect
            try:
                # a probe that goes unanswered is how a dialect is ruled out: not a timeout fault
                ans = self.ch.request(request_read("SCdevicestate"), timeout, count_timeout=False)
            except ColaTimeoutError:
                if self.ch.stop_event is not None and self.ch.stop_event.is_set():
                    raise
                log.info("no answer to the CoLa-%s probe within %g s", dialect.value, timeout)
                continue
            except SopasError as exc:  # an sFA is an answer too: the dialect is understood
                log.info("CoLa-%s probe answered %s", dialect.value, exc)
                return dialect, -1
            got = ans.dialect or dialect
            self.ch.dialect = got
            state = int(ans.args[0]) if ans.args and isinstance(ans.args[0], int) else -1
            log.info("sensor speaks CoLa-%s (SCdevicestate %d)", got.value, state)
            return got, state
        names = "/".join(f"CoLa-{d.value}" for d in order)
        junk = codec.stats.garbage_bytes - before + codec.unframed
        sent = f"; it sent {junk} bytes that form no telegram" if junk else ""
        raise ColaTimeoutError(f"the sensor answered no SCdevicestate probe ({names}){sent}")

    def switch_dialect(self, target: Dialect, password: str) -> None:
        """Log in and write EIHstCola (0 = CoLa-A, 1 = CoLa-B); the caller reconnects after it."""
        self.login(password)
        log.info("switching the sensor from CoLa-%s to CoLa-%s", self.dialect.value, target.value)
        self.ch.request(request_write("EIHstCola", 1 if target is Dialect.B else 0))

    # login --------------------------------------------------------------------------------

    def login(self, password: str, level: int = 3) -> None:
        """``SetAccessMode level hash``; raises :class:`AccessDeniedError` if refused."""
        try:
            ans = self.ch.request(request_method("SetAccessMode", level, password_hash(password)))
        except SopasError as exc:
            if exc.code in (1, 10):
                raise AccessDeniedError(f"SetAccessMode level {level} refused: {exc}") from exc
            raise
        if not ans.args or int(ans.args[0]) != 1:
            raise AccessDeniedError(
                f"SetAccessMode level {level} refused by the sensor (wrong password?)"
            )

    def logout(self) -> None:
        """``sMN Run``: leave the user level; new parameters take effect."""
        self._method("Run", success=1)

    def _method(self, name: str, *, success: int) -> None:
        """``sMN name``; :class:`DeviceError` unless its answer's status is ``success`` (1 for
        Run and mEEwriteall; 0 for the LMC methods, whose answer may also carry no status)."""
        ans = self.ch.request(request_method(name))
        if ans.args[:1] != (success,) and (success == 1 or ans.args):
            raise DeviceError(f"sMN {name} failed (answer {ans.args!r})")

    # identity -----------------------------------------------------------------------------

    def read_optional_text(self, name: str) -> tuple[str, ...] | None:
        """A string variable (FirmwareVersion, DeviceIdent); None if the device has no such one."""
        try:
            ans = self.ch.request(request_read(name))
        except SopasError as exc:
            log.info("sRN %s: %s (not supported by this device)", name, exc)
            return None
        raw = ans.raw
        return (_text(raw.data),) if raw is not None else tuple(_text(v) for v in ans.args)

    def read_scan_config(self) -> ScanConfig:
        return _scan_config(self.ch.request(request_read("LMPscancfg")).args, "LMPscancfg")

    def read_output_range(self) -> OutputRange:
        args = self.ch.request(request_read("LMPoutputRange")).args
        if len(args) < 4 or int(args[0]) < 1:
            raise DeviceError(f"LMPoutputRange: no sector in {args!r}")
        return OutputRange(int(args[1]), int(args[2]), int(args[3]))

    # configuration ------------------------------------------------------------------------

    def set_scan_config(self, frequency: int, resolution: int) -> ScanConfig:
        """``mLMPsetscancfg`` (needs login); the status code becomes a clear error."""
        tel = request_method("mLMPsetscancfg", frequency, 1, resolution, -450000, 2250000)
        ans = self.ch.request(tel)
        status = int(ans.args[0]) if ans.args else 5
        if status != 0:
            what = SCANCFG_STATUS.get(status, f"status {status}")
            raise ConfigurationRejectedError(
                f"the sensor rejected {frequency / 100:g} Hz at {resolution / 10000:g} deg: "
                f"{what} (mLMPsetscancfg status {status}; the LMS1xx runs 25 Hz/0.25 deg, "
                "25 Hz/0.5 deg or 50 Hz/0.5 deg)"
            )
        if len(ans.args) >= 6:
            return _scan_config(ans.args[1:], "mLMPsetscancfg")
        return ScanConfig(frequency, resolution, -450000, 2250000)

    def set_output_range(self, resolution: int, start: int, stop: int) -> None:
        """``sWN LMPoutputRange 1 res start stop`` (needs login), angles 1/10000 deg."""
        what = f"the output range {start / 1e4:g}..{stop / 1e4:g} deg"
        self._write(what, request_write("LMPoutputRange", 1, resolution, start, stop))

    def set_scan_data_config(self, cfg: ScanDataConfig) -> None:
        """``sWN LMDscandatacfg`` (needs login)."""
        self._write(f"the scan content {cfg}", request_write("LMDscandatacfg", *cfg.args()))

    def _write(self, what: str, tel: Telegram) -> None:
        """Request the write ``tel``; an ``sFA`` that refuses the value is a
        :class:`ConfigurationRejectedError` naming ``what``."""
        try:
            self.ch.request(tel)
        except SopasError as exc:
            if exc.code not in VALUE_REJECTED_CODES:
                raise
            raise ConfigurationRejectedError(f"the sensor rejected {what}: {exc}") from exc

    def save_parameters(self) -> None:
        """``mEEwriteall``: store the parameters in the device's EEPROM."""
        self._method("mEEwriteall", success=1)

    # measuring ----------------------------------------------------------------------------

    def start_measurement(self) -> None:
        self._method("LMCstartmeas", success=0)

    def stop_measurement(self) -> None:
        self._method("LMCstopmeas", success=0)

    def device_state(self) -> int:
        ans = self.ch.request(request_read("SCdevicestate"))
        return int(ans.args[0]) if ans.args else -1

    def wait_ready(
        self,
        timeout: float,
        *,
        poll_interval: float = 0.5,
        log_every: float = 5.0,
        sleep: Callable[[float], object] | None = None,
    ) -> float:
        """Poll SCdevicestate until 1 (only after Run: it reads 0 while logged in).

        Logs a line while waiting; returns the seconds waited. Raises :class:`ColaTimeoutError`
        after ``timeout`` s, :class:`DeviceError` if the device reports its error state.
        """
        stop = self.ch.stop_event
        wait = sleep or (stop.wait if stop is not None else time.sleep)
        t0 = self.ch.clock()
        next_log = t0
        while True:
            state = self.device_state()
            waited = self.ch.clock() - t0
            if state == 1:
                if waited > poll_interval:
                    log.info("sensor ready after %.1f s", waited)
                return waited
            if state == 2:
                raise DeviceError("the sensor reports SCdevicestate 2 (error)")
            if waited >= timeout:
                raise ColaTimeoutError(
                    f"sensor not ready after {timeout:g} s (SCdevicestate {state}: "
                    f"{DEVICE_STATES.get(state, 'unknown')})"
                )
            if self.ch.clock() >= next_log:
                log.info(
                    "waiting for the sensor to be ready (SCdevicestate %d) since %.1f s",
                    state,
                    waited,
                )
                next_log = self.ch.clock() + log_every
            if stop is not None and stop.is_set():
                raise ColaTimeoutError("stopped while waiting for the sensor to be ready")
            wait(min(poll_interval, max(0.0, timeout - waited)))

    def subscribe_scans(self, on: bool = True, timeout: float | None = None) -> None:
        """``sEN LMDscandata 1|0`` and its ``sEA``."""
        ans = self.ch.request(request_event("LMDscandata", on), timeout)
        if ans.args and int(ans.args[0]) != int(on):
            raise DeviceError(f"sEN LMDscandata {int(on)} answered {int(ans.args[0])}")

    def poll_scan(self, timeout: float | None = None) -> Telegram:
        """``sRN LMDscandata`` -> the ``sRA LMDscandata`` with the last measured scan."""
        return self.ch.request(request_read("LMDscandata"), timeout)

    def shutdown(self, *, streaming: bool, stop_measurement: bool, password: str) -> None:
        """The clean stop: ``sEN LMDscandata 0``, then (when asked) login + ``LMCstopmeas``.

        Best effort with a short timeout per step: errors are logged, not raised.
        """
        timeout = min(self.ch.request_timeout_s, 0.5)
        steps: list[tuple[str, Callable[[], object]]] = []
        if streaming:
            steps.append(("sEN LMDscandata 0", lambda: self.subscribe_scans(False, timeout)))
        if stop_measurement:
            steps.append(("SetAccessMode", lambda: self.login(password)))
            steps.append(("LMCstopmeas", self.stop_measurement))
        saved, self.ch.stop_event = self.ch.stop_event, None  # a stop request must not cut this
        try:
            for what, step in steps:
                try:
                    step()
                except (DeviceError, SopasError, ColaTimeoutError, ConnectionError) as exc:
                    log.info("clean stop: %s failed: %s", what, exc)
                    if isinstance(exc, ConnectionError):
                        return
        finally:
            self.ch.stop_event = saved
