"""The emulated LMS100: a device state machine on the codec's DEVICE role (cola-lms1xx.md 3, 5, 6).

Sans-IO like the codec: no sockets, threads or clocks inside. The server passes the monotonic
time ``now`` (s) into every call and holds :attr:`Device.lock` around them. Answers are
:class:`~driver.cola.Telegram` objects with typed values; the codec encodes them per dialect, so
there is no table of canned bytes anywhere.

State per device: the EIHstCola dialect, the scan configuration (frequency 1/100 Hz, resolution
1/10000 deg; a written one becomes active on ``Run`` or when the writer disconnects), the output
range (stored verbatim, snapped to the angular grid when scans are made), LMDscandatacfg (which
channels, 8/16-bit RSSI, time block, output interval), the measuring phase, telegram and scan
counters, the device clock (us since power-up) and calendar (1970-01-01 at power-up), identity
and the field configuration. What ``mEEwriteall`` saved survives a restart; the rest does not.

State per connection (:class:`Session`): the access level and the subscriptions.

Phases: ``boot`` (power-up warm-up) -> ``measuring``; ``LMCstopmeas`` / ``LMCstandby`` ->
``stopped``; ``LMCstartmeas`` while stopped -> ``spinup`` -> ``measuring``, while measuring: a new
measuring run from the mirror's next revolution (scan counter from 0, as the spinning LMS111
did); a new frequency or resolution (on ``Run``) -> ``spinup`` for ``respin_s``. STlms: boot 1,
2 then 4, 5, 6; spin-up 4, 5, 6; measuring 7; stopped 3. SCdevicestate: 0 while the asking
connection is logged in or the device is busy (boot / spin-up), else 1.

Scan timing: scan ``k`` of a measuring run starts at device time ``t0 + k * 1e6 / f`` us (or at
the recorded offsets of a replay) and is sent ``tx_delay_us`` (about 3.2 ms) later; deadlines are
absolute on the monotonic clock, so no error accumulates. A scan starts where the spinning mirror
passes the first beam's angle, so the scans of every run fall on one grid of revolutions, set
when the mirror came up to speed (power-up, a spin-up) or by ``mirror_phase_s``: a new run on a
spinning mirror does not shift it. Two devices started apart thus scan out of phase, as two real
ones do. The first ``startup_status_scans`` scans of a run carry device status ``01 00``. A new
subscriber's first scan is the next scan of the running measurement that starts after its
``sEA`` (it arrives 3-24 ms later at 50 Hz, cola-lms1xx.md 6.5 item 8); ``first_scan_delay_s``
and the ``late-first-scan`` fault hold it back further, for tests of clients that time out.

The defaults model the usual case, a device that has been on for a while: measuring as soon as
it is created (``warmup_s`` 0) and at once after ``LMCstartmeas`` (``spinup_s`` 0). A positive
``warmup_s`` simulates a power-on.
"""

from __future__ import annotations

import logging
import math
import random
import re
import threading
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from driver.cola import (
    REQUEST_KINDS,
    DeviceTime,
    Dialect,
    ProtocolIssue,
    Telegram,
    answer,
    sopas_error,
)
from driver.errors import ConfigError
from fakesensor.faults import FaultPlan
from fakesensor.fields import field_value
from fakesensor.sources import (
    DEVICE_START_ANGLE,
    DEVICE_STOP_ANGLE,
    ScanSource,
    SourceFrame,
    n_beams_for,
)

log = logging.getLogger("fakesensor.device")

#: SetAccessMode level -> password hash (cola-lms1xx.md 3.1).
PASSWORD_HASHES: dict[int, int] = {2: 0xB21ACE26, 3: 0xF4724744, 4: 0x81BE23AA}
#: The user level protected writes and methods need ("acc3").
CONFIG_LEVEL = 3
#: Valid (frequency 1/100 Hz, resolution 1/10000 deg) pairs of the LMS1xx.
VALID_SCAN_CONFIGS: frozenset[tuple[int, int]] = frozenset(
    {(2500, 2500), (2500, 5000), (5000, 5000)}
)
_FREQS = frozenset({2500, 5000})
_RESOLUTIONS = frozenset({2500, 5000})

#: Answer latency of the real LMS111 (s), used when the server runs with ``latency=True``.
LATENCY_S: dict[str, float] = {
    "SetAccessMode": 0.0028,
    "ODpwrc": 0.0026,
    "LMCstartmeas": 0.0139,
    "LFErec": 0.0020,
    "LMDscandatacfg": 0.0039,
}
_DEFAULT_LATENCY_S = 0.0013

_PROTECTED_WRITES = frozenset({"EIHstCola", "LMPoutputRange", "LMDscandatacfg", "LocationName"})
_READ_ONLY = frozenset(
    {"FirmwareVersion", "DeviceIdent", "SCdevicestate", "ODoprh", "ODpwrc", "LMPscancfg", "STlms"}
    | {"LIDinputstate", "LIDoutputstate", "LMDscandata"}
)
_PROTECTED_METHODS = frozenset(
    {"mLMPsetscancfg", "LMCstartmeas", "LMCstopmeas", "LMCstandby", "mEEwriteall"}
)
_EVENTS = frozenset({"LMDscandata", "LFErec", "LIDoutputstate", "LIDinputstate"})
_FIELD = re.compile(r"field(\d{3})\Z")
_US = 1_000_000
#: Behind schedule by more than this (s), due scans are skipped rather than sent in a burst.
MAX_CATCH_UP_S = 1.0
#: Ground truths kept (the most recent emitted scans), for evaluation by scan counter.
MAX_TRUTHS = 1024
#: The next scan's source frame is made this long (s) before its deadline.
PREPARE_LEAD_S = 0.012
_WRAP32 = 1 << 32
#: The largest mirror drift (ppm) a device is configured with: 5 %.
MAX_DRIFT_PPM = 50_000.0


@dataclass(frozen=True)
class DeviceConfig:
    """The device at power-up (what the CLI flags set).

    ``frequency`` in 1/100 Hz, ``resolution`` in 1/10000 deg; delays in s; ``tx_delay_us`` the
    scan start -> transmission time (us). ``mirror_phase_s``: scans start at monotonic times
    ``mirror_phase_s + k / f`` (s, any k); ``None``: where the mirror came up to speed.
    ``mirror_drift_ppm``: each revolution takes this much longer than ``1 / f`` (ppm; the
    device clock stays true): a motor's small error, or a large one that walks several fake
    devices through every phase relative to each other within a short run.
    """

    dialect: Dialect = Dialect.A
    lenient: bool = False
    frequency: int = 5000
    resolution: int = 5000
    warmup_s: float = 0.0
    spinup_s: float = 0.0
    respin_s: float = 2.0
    first_scan_delay_s: float = 0.0
    startup_status_scans: int = 7
    tx_delay_us: int = 3200
    mirror_phase_s: float | None = None
    mirror_drift_ppm: float = 0.0
    serial_number: int = 11270483
    device_name: str = "LMS10x_FieldEval"
    device_version: str = "V1.36-21.10.2010"
    firmware: str = "V1.80.2  "
    location: str = "not defined"
    operating_hours: int = 0x456  # 1/10 h
    power_on_count: int = 0x3F
    seed: int = 0

    @classmethod
    def from_options(
        cls,
        *,
        dialect: str = "a",
        frequency_hz: float = 50.0,
        resolution_deg: float = 0.5,
        **kw: Any,
    ) -> DeviceConfig:
        """From CLI-style values (``"a"``/``"b"``, Hz, deg); an invalid pair is a ConfigError."""
        d = str(dialect).strip().upper()
        if d not in ("A", "B"):
            raise ConfigError(f"dialect must be a or b, not {dialect!r}")
        freq = round(float(frequency_hz) * 100)
        res = round(float(resolution_deg) * 10000)
        if (freq, res) not in VALID_SCAN_CONFIGS:
            raise ConfigError(
                f"{frequency_hz} Hz / {resolution_deg} deg is not an LMS100 configuration "
                "(25 Hz / 0.25, 25 Hz / 0.5, 50 Hz / 0.5)"
            )
        for key in ("warmup_s", "spinup_s", "respin_s", "first_scan_delay_s"):
            if key in kw and not 0 <= float(kw[key]) <= 3600:
                raise ConfigError(f"{key} must be 0..3600 s, got {kw[key]}")
        phase = kw.get("mirror_phase_s")
        if phase is not None and not math.isfinite(float(phase)):
            raise ConfigError(f"mirror_phase_s must be a finite number of s, got {phase}")
        if not abs(float(kw.get("mirror_drift_ppm", 0.0))) <= MAX_DRIFT_PPM:  # NaN fails too
            raise ConfigError(
                f"mirror_drift_ppm must be within +-{MAX_DRIFT_PPM:g}, got {kw['mirror_drift_ppm']}"
            )
        return cls(dialect=Dialect(d), frequency=freq, resolution=res, **kw)


@dataclass
class Persistent:
    """What a restart keeps (the EEPROM): written by ``mEEwriteall``."""

    dialect: Dialect
    frequency: int
    resolution: int
    output_range: tuple[int, ...]
    scandatacfg: tuple[int, ...]
    location: str


@dataclass(eq=False)
class Session:
    """One client connection's state. ``transport`` is the server's handle (opaque here)."""

    peer: str
    level: int = 0
    subscriptions: set[str] = field(default_factory=set)
    stream_from: float = 0.0  # monotonic time; scans that start earlier are not streamed
    stream_dialect: Dialect | None = None
    wrote_config: bool = False
    outputstate_due: float | None = None
    event_dialect: Dialect | None = None
    transport: Any = None
    closed: bool = False


@dataclass(frozen=True)
class Outgoing:
    """An answer to send: ``telegram`` in ``dialect``, ideally after ``delay`` s."""

    telegram: Telegram
    dialect: Dialect
    delay: float = 0.0


@dataclass(frozen=True)
class Delivery:
    """One telegram (encoded once per dialect by the server) for several sessions."""

    telegram: Telegram
    dialect: Dialect
    sessions: tuple[Session, ...]
    is_scan: bool = True


@dataclass
class TickResult:
    deliveries: list[Delivery] = field(default_factory=list)
    scans_produced: int = 0
    restart: float | None = None  # a restart fault fired: down time (s)


class Device:
    """The LMS100 model. Call every method with :attr:`lock` held."""

    def __init__(
        self,
        config: DeviceConfig,
        source: ScanSource,
        faults: FaultPlan | None = None,
        *,
        now: float,
    ) -> None:
        self.config = config
        self.source = source
        self.faults = faults or FaultPlan()
        self.lock = threading.RLock()
        self.sessions: list[Session] = []
        self.saved = Persistent(
            dialect=config.dialect,
            frequency=config.frequency,
            resolution=config.resolution,
            output_range=(1, config.resolution, DEVICE_START_ANGLE, DEVICE_STOP_ANGLE),
            scandatacfg=(1, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 1),  # DIST1, every scan
            location=config.location,
        )
        self._factory = self.saved
        self.restarts = 0
        self._paced_by_frequency = source.interval(0) is None
        self._power_on(now)

    def factory_reset(self, now: float) -> None:
        """As new: sessions gone, nothing saved by ``mEEwriteall``, no restarts, powered on at
        ``now`` (warm-up as configured)."""
        self.saved = self._factory
        self.reboot(now)
        self.restarts = 0

    # --- power --------------------------------------------------------------------------------

    def _power_on(self, now: float) -> None:
        s = self.saved
        self.power_on_at = now
        self.dialect = s.dialect
        self.frequency, self.resolution = s.frequency, s.resolution  # active
        self.pending_scancfg = (s.frequency, s.resolution)  # as written (LMPscancfg reads it)
        self.output_range = s.output_range
        self.scandatacfg = s.scandatacfg
        self.location = s.location
        self.telegram_counter = 0
        self.scans_since_power = 0  # device-wide, for device faults
        self.frame_index = 0  # source frames used since power-up
        self.phase = "boot"
        self.phase_started = now
        self.ready_at: float | None = now + self.config.warmup_s
        self.measure_start = 0.0
        self.mirror_origin: float | None = None  # a scan start of the spinning mirror (s)
        self.run_index = 0  # scans of the current measuring run
        self.run_offset = 0.0  # s from measure_start to the next scan's start (replay pacing)
        self.last_scan: Any = None
        self._last: tuple[Any, ...] | None = None
        self._frame_cache: tuple[tuple[int, int], SourceFrame] | None = None
        self._measure_start_us = 0
        self.truths: OrderedDict[int, Any] = OrderedDict()
        self._rng = random.Random(self.config.seed)

    def reboot(self, now: float) -> None:
        """Power-cycle: sessions are gone, counters and clocks reset, saved settings reloaded."""
        self.restarts += 1
        for s in self.sessions:
            s.closed = True
        self.sessions = []
        self._power_on(now)

    # --- clocks --------------------------------------------------------------------------------

    def device_us(self, t: float) -> int:
        """The device clock at monotonic time ``t``: us since power-up, wrapping at 2**32."""
        return round((t - self.power_on_at) * _US) % _WRAP32

    def calendar(self, t: float) -> DeviceTime:
        """The device's calendar clock: 1970-01-01 00:00:00 at power-up."""
        us = max(0, round((t - self.power_on_at) * _US))
        secs, micro = divmod(us, _US)
        days, secs = divmod(secs, 86400)
        return DeviceTime(
            1970, 1, 1 + min(days, 27), secs // 3600, secs // 60 % 60, secs % 60, micro
        )

    # --- phases --------------------------------------------------------------------------------

    def _update(self, now: float) -> None:
        if self.phase in ("boot", "spinup") and self.ready_at is not None and now >= self.ready_at:
            self._start_measuring(self.ready_at)

    def _start_measuring(self, t: float) -> None:
        """A measuring run whose first scan starts at the mirror's first revolution from ``t``."""
        t = self._next_revolution(t)
        self.phase = "measuring"
        self.phase_started = t
        self.ready_at = None
        self.measure_start = t
        self._measure_start_us = self.device_us(t)
        self.run_index = 0
        self.run_offset = 0.0
        self.truths.clear()
        log.info("measuring at %.2f Hz / %.4f deg", self.frequency / 100, self.resolution / 1e4)

    def _next_revolution(self, t: float) -> float:
        """The first scan start of the spinning mirror at or after ``t`` (s); ``t`` itself when
        the mirror has just come up to speed (its revolutions start there) or a replay paces
        the scans by its recorded gaps."""
        origin = self.config.mirror_phase_s
        if origin is None:
            origin = self.mirror_origin
        if origin is None or not self._paced_by_frequency:
            self.mirror_origin = t
            return t
        period = self.period_s()
        k = math.ceil((t - origin) / period - 1e-9)
        self.mirror_origin = origin + k * period
        return self.mirror_origin

    def period_s(self) -> float:
        """One revolution of the mirror, i.e. the time from one scan start to the next (s)."""
        return 100.0 / self.frequency * (1.0 + self.config.mirror_drift_ppm * 1e-6)

    def _spin(self, now: float, seconds: float) -> None:
        self.mirror_origin = None  # the mirror stops (or changes speed): a new grid at speed
        self.phase = "spinup"
        self.phase_started = now
        self.ready_at = now + seconds
        if seconds <= 0:
            self._start_measuring(now)

    def finish_delay(self, now: float) -> None:
        """End the current warm-up or spin-up at ``now`` (tests and demos)."""
        if self.phase in ("boot", "spinup"):
            self.ready_at = now
            self._update(now)

    @property
    def measuring(self) -> bool:
        return self.phase == "measuring"

    def stlms_status(self, now: float) -> int:
        """STlms status code 0..7 (cola-lms1xx.md 3.8)."""
        self._update(now)
        if self.phase == "measuring":
            return 7
        if self.phase == "stopped":
            return 3
        total = (self.ready_at or now) - self.phase_started
        frac = 1.0 if total <= 0 else (now - self.phase_started) / total
        if self.phase == "boot":
            if frac < 1 / 3:
                return 1
            if frac < 2 / 3:
                return 2
            frac = (frac - 2 / 3) * 3
        if frac < 0.5:
            return 4
        return 5 if frac < 0.9 else 6

    def device_state(self, session: Session, now: float) -> int:
        """SCdevicestate for ``session``: 0 busy or logged in, 1 ready."""
        self._update(now)
        return 0 if session.level > 0 or self.phase in ("boot", "spinup") else 1

    # --- sessions ------------------------------------------------------------------------------

    def open_session(self, peer: str, now: float) -> Session:
        s = Session(peer)
        self.sessions.append(s)
        return s

    def close_session(self, session: Session, now: float) -> None:
        if session.closed:
            return
        session.closed = True
        if session in self.sessions:
            self.sessions.remove(session)
        if session.level > 0 and session.wrote_config:
            self._apply_config(now)

    # --- requests ------------------------------------------------------------------------------

    def handle(
        self, session: Session, event: Telegram | ProtocolIssue, now: float
    ) -> list[Outgoing]:
        """Answers to one request (or to a protocol issue: a malformed request gets an sFA)."""
        self._update(now)
        if isinstance(event, ProtocolIssue):
            return self._malformed(session, event)
        tel = event
        if tel.dialect is not None and tel.dialect is not self.dialect and not self.config.lenient:
            log.info(
                "%s: %s in CoLa-%s ignored (device speaks CoLa-%s)",
                session.peer,
                tel.command,
                tel.dialect.value,
                self.dialect.value,
            )
            return []
        dialect = tel.dialect or self.dialect
        override = self.faults.answer_override(tel.kind, tel.name)
        if override is not None:
            action, code = override
            if action == "drop":
                return []
            return [Outgoing(sopas_error(code), dialect)]
        try:
            reply = self._dispatch(session, tel, dialect, now)
        except _Refusal as r:
            reply = sopas_error(r.code)
        if reply is None:
            return []
        return [Outgoing(reply, dialect, LATENCY_S.get(tel.name, _DEFAULT_LATENCY_S))]

    def _malformed(self, session: Session, issue: ProtocolIssue) -> list[Outgoing]:
        """A well-framed request whose arguments do not parse -> sFA; anything else: silence."""
        dialect, payload = issue.dialect, issue.payload
        if dialect is None or payload is None:
            return []  # not a frame at all
        parts = payload.split(b" ", 2)
        kind = parts[0].decode("latin-1")
        if kind not in REQUEST_KINDS or len(parts) < 2:
            return []  # not a request at all (e.g. sick-scan-tcp's repr copy): stay silent
        if dialect is not self.dialect and not self.config.lenient:
            return []
        code = 8  # BUFFER_UNDERFLOW: arguments missing or too short
        if dialect is Dialect.A and len(parts) == 3:
            tokens = parts[2].split(b" ")
            if any(not re.fullmatch(rb"[+-]?[0-9A-Fa-f]+", t) for t in tokens):
                code = 17  # COLA_A_INVALID_CHARACTER
        name = parts[1][:40].decode("latin-1")
        log.info("%s: malformed %s %s -> sFA %d", session.peer, kind, name, code)
        return [Outgoing(sopas_error(code), dialect)]

    def _dispatch(self, s: Session, tel: Telegram, dialect: Dialect, now: float) -> Telegram | None:
        kind, name = tel.kind, tel.name
        if kind == "sRN":
            return self._read(s, name, now)
        if kind == "sWN":
            return self._write(s, tel)
        if kind == "sMN":
            return self._method(s, tel, now)
        if kind == "sEN":
            return self._event(s, tel, dialect, now)
        if kind == "sRI":
            raise _Refusal(3)
        raise _Refusal(12)

    # --- sRN
    def _read(self, s: Session, name: str, now: float) -> Telegram:
        if name == "LMDscandata":
            return self._poll(now)
        c = self.config
        f, r = self.pending_scancfg
        reads: dict[str, Callable[[], tuple[Any, ...]]] = {
            "SCdevicestate": lambda: (self.device_state(s, now),),
            "FirmwareVersion": lambda: (c.firmware,),
            "DeviceIdent": lambda: (c.device_name, c.device_version),
            "LocationName": lambda: (self.location,),
            "ODoprh": lambda: (c.operating_hours + round((now - self.power_on_at) / 360),),
            "ODpwrc": lambda: (c.power_on_count + self.restarts,),
            "EIHstCola": lambda: (1 if self.dialect is Dialect.B else 0,),
            "LMPoutputRange": lambda: self.output_range,
            "LMPscancfg": lambda: (f, 1, r, DEVICE_START_ANGLE, DEVICE_STOP_ANGLE),
            "LMDscandatacfg": lambda: self.scandatacfg,
            "STlms": lambda: self._stlms(now),
            # as the LMS111 answers: counter 0, inputs 2
            "LIDinputstate": lambda: (1, 0, 2, 2, 2, 2, None),
            "LIDoutputstate": lambda: self._outputstate(now),
        }
        if name in reads:
            values = reads[name]()
        else:
            m = _FIELD.match(name)
            values = field_value(int(m.group(1))) if m else None
        if values is None:
            raise _Refusal(3)
        return answer("sRA", name, *values)

    def _stlms(self, now: float) -> tuple[Any, ...]:
        """The STlms answer: status, temperature ok, device clock, three zeros."""
        cal = self.calendar(now)
        hms = f"{cal.hour:02d}:{cal.minute:02d}:{cal.second:02d}"
        date = f"{cal.day:02d}.{cal.month:02d}.{cal.year:04d}"
        return (self.stlms_status(now), 0, hms, date, 0, 0, 0)

    def _outputstate(self, now: float) -> tuple[Any, ...]:
        outputs = ((0, 0), (0, 0), (0, 0)) + ((2, 0),) * 8
        return (1, self.device_us(now), outputs, None)

    # --- sWN
    def _write(self, s: Session, tel: Telegram) -> Telegram:
        name, args = tel.name, tel.args
        if name not in _PROTECTED_WRITES:
            raise _Refusal(10 if name in _READ_ONLY or _FIELD.match(name) else 3)
        if s.level < CONFIG_LEVEL:
            raise _Refusal(10)
        if tel.raw is not None:
            raise _Refusal(8)
        if name == "EIHstCola":
            if args[0] not in (0, 1):
                raise _Refusal(4)
            new = Dialect.B if args[0] else Dialect.A
            if new is not self.dialect:
                log.info("EIHstCola: CoLa-%s -> CoLa-%s", self.dialect.value, new.value)
            self.dialect = new
        elif name == "LMPoutputRange":
            n, res, start, stop = ((*args, 0, 0, 0, 0))[:4]
            if n != 1 or len(args) != 4:
                raise _Refusal(4)
            if not (DEVICE_START_ANGLE - res <= start < stop <= DEVICE_STOP_ANGLE + res):
                raise _Refusal(4)
            self.output_range = tuple(args)
        elif name == "LMDscandatacfg":
            if args[11] < 1 or args[0] & 0x03 == 0:
                raise _Refusal(4)
            self.scandatacfg = tuple(args)
        elif name == "LocationName":
            self.location = args[0]
        s.wrote_config = True
        return answer("sWA", name)

    # --- sMN
    def _method(self, s: Session, tel: Telegram, now: float) -> Telegram:
        name, args = tel.name, tel.args
        if name == "SetAccessMode":
            level, pw = args
            ok = PASSWORD_HASHES.get(level) == pw
            if ok:
                s.level = level
            verdict = "accepted" if ok else "refused"
            log.info("%s: SetAccessMode level %d %s", s.peer, level, verdict)
            return answer("sAN", name, 1 if ok else 0)
        if name == "Run":
            was, s.level = s.level, 0
            if was > 0:
                self._apply_config(now)
            return answer("sAN", name, 1)
        if name not in _PROTECTED_METHODS:
            raise _Refusal(2)
        if s.level < CONFIG_LEVEL:
            raise _Refusal(1)
        if name == "mLMPsetscancfg":
            return self._set_scan_config(s, args)
        if name == "LMCstartmeas":
            if self.phase == "stopped":
                self._spin(now, self.config.spinup_s)
            elif self.phase == "measuring":  # already spinning: a new run at once (LMS111:
                self._start_measuring(now)  # scan counter from 0, status 01 00 again)
            return answer("sAN", name, 0)
        if name in ("LMCstopmeas", "LMCstandby"):
            self.phase = "stopped"
            self.phase_started = now
            self.ready_at = None
            return answer("sAN", name, 0)
        if name == "mEEwriteall":
            f, r = self.pending_scancfg
            self.saved = Persistent(
                self.dialect, f, r, self.output_range, self.scandatacfg, self.location
            )
            return answer("sAN", name, 1)
        raise _Refusal(2)

    def _set_scan_config(self, s: Session, args: tuple[Any, ...]) -> Telegram:
        if len(args) < 5:
            raise _Refusal(8)
        freq, n, res, start, stop = args[:5]
        status = 0
        if freq not in _FREQS:
            status |= 1
        if res not in _RESOLUTIONS:
            status |= 2
        if status == 0 and (freq, res) not in VALID_SCAN_CONFIGS:
            status = 2  # 50 Hz needs 0.5 deg: the resolution is invalid at this frequency
        if status == 0 and (n != 1 or not DEVICE_START_ANGLE <= start < stop <= DEVICE_STOP_ANGLE):
            status = 4
        if status == 0:
            self.pending_scancfg = (freq, res)
            s.wrote_config = True
        f, r = self.pending_scancfg
        log.info("%s: mLMPsetscancfg %d %d -> status %d", s.peer, freq, res, status)
        return answer(
            "sAN", "mLMPsetscancfg", status, f, 1, r, DEVICE_START_ANGLE, DEVICE_STOP_ANGLE
        )

    def _apply_config(self, now: float) -> None:
        """Make the written scan configuration active (Run, or the writer leaving)."""
        f, r = self.pending_scancfg
        if (f, r) == (self.frequency, self.resolution):
            return
        self.frequency, self.resolution = f, r
        if self.phase in ("measuring", "spinup"):
            log.info("new scan configuration: re-spinning for %.2f s", self.config.respin_s)
            self._spin(now, self.config.respin_s)

    # --- sEN
    def _event(self, s: Session, tel: Telegram, dialect: Dialect, now: float) -> Telegram:
        name = tel.name
        if name not in _EVENTS:
            raise _Refusal(15)
        on = bool(tel.args[0]) if tel.args and isinstance(tel.args[0], int) else None
        if on is None:
            raise _Refusal(8)
        if on:
            s.subscriptions.add(name)
            if name == "LMDscandata":
                # the next scan that starts after the sEA, unless held back on purpose
                held = self.config.first_scan_delay_s + self.faults.first_scan_delay()
                s.stream_from = now + held
                s.stream_dialect = dialect
            if name == "LIDoutputstate":
                s.outputstate_due = now + 0.2
                s.event_dialect = dialect
        else:
            s.subscriptions.discard(name)
            if name == "LIDoutputstate":
                s.outputstate_due = None
        return answer("sEA", name, 1 if on else 0)

    # --- scans ---------------------------------------------------------------------------------

    def next_scan_due(self) -> float | None:
        """Monotonic send time of the next scan (``None`` when not measuring)."""
        if not self.measuring:
            return None
        # paced: an exact multiple of the period, no accumulated error
        offset = self.run_index * self.period_s() if self._paced_by_frequency else self.run_offset
        return self.measure_start + offset + self.config.tx_delay_us / _US

    def frame_needed(self, now: float) -> tuple[int, int] | None:
        """``(frame index, resolution)`` of the next scan's source frame when it is due within
        :data:`PREPARE_LEAD_S`, someone will get it, and it is not made yet; else ``None``.

        The server makes that frame outside the lock and hands it over with :meth:`store_frame`,
        so the (expensive) ray casting happens before the deadline, not at it."""
        due = self.next_scan_due()
        subscribed = any("LMDscandata" in s.subscriptions for s in self.sessions)
        if due is None or due - now > PREPARE_LEAD_S or not subscribed:
            return None
        key = (self.frame_index, self.resolution)
        return None if self._frame_cache and self._frame_cache[0] == key else key

    def sample_scan(self) -> Any:
        """A scan of the next frame, made now and thrown away: it pays the first-use costs (the
        source's set-up, imports) before a client waits for it. The frame is kept for use."""
        key = (self.frame_index, self.resolution)
        frame = self._frame(self.frame_index)
        self.store_frame(key, frame)
        return self._build_scan(frame, 0, 0, self.power_on_at, 0, (0, 0))

    def store_frame(self, key: tuple[int, int], frame: SourceFrame) -> None:
        self._frame_cache = (key, frame)

    def _frame(self, index: int) -> SourceFrame:
        key = (index, self.resolution)
        if self._frame_cache and self._frame_cache[0] == key:
            return self._frame_cache[1]
        return self.source.frame(index, self.resolution)

    def next_wakeup(self, now: float) -> float | None:
        """When :meth:`tick` (or :meth:`frame_needed`) next has work: a scan, a frame to prepare,
        a phase change or an event."""
        self._update(now)
        due = self.next_scan_due()
        if due is not None and self.frame_needed(due) is not None:  # prepare it first
            due -= PREPARE_LEAD_S
        times = [t for t in (due, self.ready_at) if t is not None]
        times += [s.outputstate_due for s in self.sessions if s.outputstate_due is not None]
        return min(times) if times else None

    def tick(self, now: float) -> TickResult:
        """Make every scan (and event) that is due at ``now``."""
        result = TickResult()
        self._update(now)
        for s in self.sessions:
            if s.outputstate_due is not None and s.outputstate_due <= now:
                s.outputstate_due = None
                tel = answer("sSN", "LIDoutputstate", *self._outputstate(now))
                d = s.event_dialect if self.config.lenient and s.event_dialect else self.dialect
                result.deliveries.append(Delivery(tel, d, (s,), is_scan=False))
        while self.measuring:
            due = self.next_scan_due()
            if due is None or due > now:
                break
            behind = now - due
            if behind > MAX_CATCH_UP_S and self._paced_by_frequency:
                # far behind (the process was paused): those scans were measured, not sent;
                # a shorter hiccup of the host is caught up by sending the due scans at once
                skip = int(behind * self.frequency / 100.0) - 1
                self.run_index += skip
                self.frame_index += skip
                self.scans_since_power += skip
                result.scans_produced += skip
                continue
            self._produce(due, result, send=True)
            for spec in self.faults.device_actions(self.scans_since_power):
                if spec.kind == "restart":
                    result.restart = spec.down
                    return result
                if spec.kind == "dialect":
                    self.dialect = Dialect(spec.to.upper())
                    log.info("fault: EIHstCola -> CoLa-%s", self.dialect.value)
        return result

    def _produce(self, due: float, result: TickResult, *, send: bool) -> None:
        k = self.run_index
        start_t = due - self.config.tx_delay_us / _US
        index = self.frame_index
        gap = self.source.interval(index)
        self.frame_index += 1
        self.run_index += 1
        self.run_offset += gap if gap is not None else self.period_s()
        self.scans_since_power += 1
        result.scans_produced += 1
        scan_counter = k % 65536
        status = (1, 0) if k < self.config.startup_status_scans else (0, 0)
        if self.faults.specs:
            word = self.faults.device_status(self.scans_since_power)
            if word:
                status = (status[0] | word & 0xFF, status[1] | word >> 8)
        interval = max(1, self.scandatacfg[11])
        receivers = tuple(
            s
            for s in self.sessions
            if "LMDscandata" in s.subscriptions and s.stream_from <= start_t and not s.closed
        )
        # what a poll would answer; the scan itself is only made when someone gets it
        drift = self.config.mirror_drift_ppm
        if self._paced_by_frequency and not drift:  # exactly +1e6/f us per scan
            start_us = (self._measure_start_us + k * 100 * _US // self.frequency) % _WRAP32
        elif self._paced_by_frequency:
            us = round(k * 100 * _US * (1.0 + drift * 1e-6) / self.frequency)
            start_us = (self._measure_start_us + us) % _WRAP32
        else:
            start_us = self.device_us(start_t)
        self._last = (index, scan_counter, start_t, status, start_us)
        self.last_scan = None
        if not (send and receivers and k % interval == 0):
            return
        scan = self._scan_for(self._last, self.telegram_counter)
        self.telegram_counter = (self.telegram_counter + 1) % 65536
        by_dialect: dict[Dialect, list[Session]] = {}
        for s in receivers:
            d = (s.stream_dialect or self.dialect) if self.config.lenient else self.dialect
            by_dialect.setdefault(d, []).append(s)
        tel = answer("sSN", "LMDscandata", scan)
        for d, sessions in by_dialect.items():
            result.deliveries.append(Delivery(tel, d, tuple(sessions)))

    def _scan_for(self, meta: tuple[Any, ...], tel_counter: int) -> Any:
        index, scan_counter, start_t, status, start_us = meta
        frame = self._frame(index)
        if frame.truth is not None:
            self.truths[scan_counter] = frame.truth
            while len(self.truths) > MAX_TRUTHS:
                self.truths.popitem(last=False)
        scan = self._build_scan(frame, scan_counter, tel_counter, start_t, start_us, status)
        self.last_scan = scan
        return scan

    def _poll(self, now: float) -> Telegram:
        """``sRN LMDscandata``: the last scan measured (one made now if there is none yet)."""
        counter = self.telegram_counter
        self.telegram_counter = (self.telegram_counter + 1) % 65536
        if self.last_scan is not None:
            scan = self.last_scan.replace(telegram_counter=counter)
        elif self._last is not None:
            scan = self._scan_for(self._last, counter)
        else:
            scan = self._scan_for((self.frame_index, 0, now, (1, 0), self.device_us(now)), counter)
            self.last_scan = None
        return answer("sRA", "LMDscandata", scan)

    def _build_scan(
        self,
        frame: SourceFrame,
        scan_counter: int,
        tel_counter: int,
        t: float,
        start_us: int,
        status: tuple[int, int],
    ) -> Any:
        from driver.cola.scandata import Channel, ScanData

        tx_us = (start_us + self.config.tx_delay_us + self._rng.randint(-100, 100)) % _WRAP32
        cfg = self.scandatacfg
        fresh = {  # what this device sets in every scan, made or replayed
            "device_status": status,
            "telegram_counter": tel_counter,
            "scan_counter": scan_counter,
            "time_since_startup_us": start_us,
            "time_of_transmission_us": tx_us,
        }
        if frame.recorded is not None:
            rec = frame.recorded
            return rec.replace(**fresh, timestamp=self.calendar(t) if rec.timestamp else None)
        res = self.resolution
        n = n_beams_for(res)
        _, _, start, stop = self.output_range[:4]
        i0 = min(n - 1, max(0, round((start - DEVICE_START_ANGLE) / res)))
        i1 = min(n - 1, max(i0, round((stop - DEVICE_START_ANGLE) / res)))
        start_angle = DEVICE_START_ANGLE + i0 * res
        dist = frame.dist_mm if frame.dist_mm is not None else np.zeros(n, np.uint16)
        dist = np.ascontiguousarray(dist[i0 : i1 + 1], dtype=np.uint16)
        rssi = frame.rssi[i0 : i1 + 1] if frame.rssi is not None else np.zeros_like(dist)
        echoes, remission, rssi16 = cfg[0], cfg[2], cfg[3]
        ch16: list[Any] = []
        ch8: list[Any] = []

        def chan(name: str, values: np.ndarray, bits: int) -> Any:
            values.setflags(write=False)
            return Channel(name, 1.0, 0.0, start_angle, res, values, bits)

        for echo in (1, 2):
            if not echoes & echo:
                continue
            d = dist if echo == 1 else np.zeros_like(dist)
            ch16.append(chan(f"DIST{echo}", d, 16))
            if remission:
                r = np.ascontiguousarray(rssi if echo == 1 else np.zeros_like(rssi), np.uint16)
                if rssi16:
                    ch16.append(chan(f"RSSI{echo}", r, 16))
                else:
                    ch8.append(chan(f"RSSI{echo}", (r >> 8).astype(np.uint8), 8))
        return ScanData(
            version=1,
            device_number=1,
            serial_number=self.config.serial_number,
            **fresh,
            inputs=(0, 0),
            outputs=(0, 0),
            reserved=0,
            scan_frequency=self.frequency,
            measurement_frequency=self.frequency * (3600000 // res) // 10000,
            encoders=((0, 0),) if (cfg[5] or cfg[6]) else (),
            channels16=tuple(ch16),
            channels8=tuple(ch8),
            position=(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0) if cfg[7] else None,
            device_name=self.location if cfg[8] else None,
            comment="fakesensor" if cfg[9] else None,
            timestamp=self.calendar(t) if cfg[10] else None,
            event=None,
        )

    def truth(self, scan_counter: int) -> Any:
        """Ground truth of the scan with ``scan_counter`` in the current run, or ``None``."""
        return self.truths.get(scan_counter)


class _Refusal(Exception):
    def __init__(self, code: int) -> None:
        self.code = code
