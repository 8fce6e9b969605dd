"""The SICK LMS100 (LMS1xx) driver: session, streaming, watchdog, reconnect, scans in SI units.

::

    from driver.lms100 import Lms100, DriverConfig
    with Lms100.open("tcp://192.168.0.1:2111", frequency_hz=50, resolution_deg=0.5) as sensor:
        print(sensor.identity)
        for scan in sensor.scans():          # driver.scan.Scan; reconnects inside
            ...                              # sensor.stop() from any thread ends the loop

``open()`` connects and runs the whole start-up (cola-lms1xx.md 8.3): dialect probe, login,
identity, configuration, LMCstartmeas, Run, SCdevicestate 1, ``sEN LMDscandata 1`` (or polling
with ``sRN LMDscandata`` in ``mode="poll"``). If that fails for a reason a retry can cure (no
connection, silence, an ``sFA``) and ``reconnect`` is on, ``open()`` returns anyway and
:meth:`Lms100.scans` keeps trying with bounded, jittered exponential backoff. Errors no retry can
cure are raised at once: a wrong password (:class:`~driver.errors.AccessDeniedError`), a rejected
configuration (:class:`~driver.errors.ConfigurationRejectedError`), bad settings
(:class:`~driver.errors.ConfigError`), a dialect mismatch (:class:`DialectMismatchError`).

While streaming, a watchdog reconnects when no scan came for ``watchdog_periods`` scan periods, and
the counters of :class:`DriverStats` say what happened.
"""

from __future__ import annotations

import logging
import math
import random
import struct
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import MISSING, dataclass, field, fields, replace
from types import TracebackType
from typing import Any, Self, TypeVar

import numpy as np

from driver.clock import ClockFilter, JitterStats
from driver.cola import Dialect, Telegram, request_read
from driver.cola.telegram import fast_new
from driver.errors import (
    AccessDeniedError,
    ColaTimeoutError,
    ConfigError,
    ConfigurationRejectedError,
    DeviceError,
    ScansegError,
    SopasError,
)
from driver.health import DeviceHealth
from driver.prewarm import Prewarm
from driver.scan import Scan, beam_angles
from driver.session import (
    BytesHook,
    ColaChannel,
    DeviceStatus,
    Lms100Session,
    ScanConfig,
    ScanDataConfig,
    TelegramHook,
)
from driver.transport import (
    Transport,
    make_transport,
    output_interval_for_link,
    parse_sensor_url,
    scan_bytes_estimate,
)

log = logging.getLogger(__name__)
_T = TypeVar("_T")

#: LMS1xx scan configurations: frequency (Hz) -> allowed resolutions (deg)
VALID_FREQUENCIES = (25.0, 50.0)
VALID_RESOLUTIONS = (0.25, 0.5)
VALID_STEPS = (0.25, 0.5, 1.0)
#: device angles (deg) the LMS1xx covers
DEVICE_ANGLE_MIN = -45.0
DEVICE_ANGLE_MAX = 225.0
#: STlms polls unanswered in a row after which a connection polls no more
STATUS_POLL_GIVE_UP = 3


class DialectMismatchError(DeviceError):
    """The sensor speaks the other CoLa dialect than configured (and no switch was asked)."""


#: errors no reconnect can cure: raised at once, whatever ``reconnect`` says
FATAL_ERRORS: tuple[type[BaseException], ...] = (
    ConfigError,
    AccessDeniedError,
    ConfigurationRejectedError,
    DialectMismatchError,
)


#: the granularity of a socket wait (s): CPython waits in poll(2), in whole ms rounded up
_WAIT_TICK_S = 0.001


@dataclass(frozen=True)
class DriverConfig:
    """Everything the driver needs; validated on construction (:class:`ConfigError`).

    Units: Hz, deg (device angles for ``output_range_deg``: -45..225, 90 = straight ahead), s.
    ``frequency_hz`` / ``resolution_deg`` are written (mLMPsetscancfg) only when given and
    different from the device's. ``step_deg`` is the output step: 1.0 gives 271 beams by taking
    every n-th beam, 0.5 / 0.25 pass the native beams (the scan must have that resolution).
    ``password`` is never logged or shown in ``repr``.
    """

    url: str = "tcp://127.0.0.1:2111"
    dialect: str = "auto"
    password: str = field(default="client", repr=False)
    frequency_hz: float | None = None
    resolution_deg: float | None = None
    step_deg: float = 1.0
    rssi: bool = False
    output_range_deg: tuple[float, float] | None = None
    request_timeout_s: float = 1.0
    ready_timeout_s: float = 45.0
    watchdog_periods: float = 5.0
    reconnect: bool = True
    backoff_initial_s: float = 0.1
    backoff_max_s: float = 5.0
    mode: str = "stream"
    # --- additions to the contract ---
    rssi_16bit: bool = False  #: RSSI as a 16-bit channel (else 8-bit)
    time_block: bool = False  #: ask for the calendar time block in each scan
    switch_dialect: bool = False  #: with dialect a|b: switch the device (EIHstCola) if needed
    save_config: bool = False  #: mEEwriteall after configuring
    stop_measurement: bool = False  #: LMCstopmeas on stop
    connect_timeout_s: float = 3.0
    ready_poll_s: float = 0.5  #: SCdevicestate poll interval
    first_scan_timeout_s: float = 2.0  #: extra grace for the first scan after sEN (real: 78 ms)
    watchdog_min_s: float = 0.5  #: the watchdog never fires sooner (a busy host delays scans)
    output_interval: int | None = None  #: every n-th scan; None: 1 on TCP, fitted on serial
    poll_interval_s: float | None = None  #: mode poll: time between polls (None: scan period)
    max_attempts: int | None = None  #: give up after this many failed attempts in a row
    #: stream mode: ask ``sRN STlms`` every this many s while scans stream on (never waiting
    #: for it: the answer is caught between scans); None: never. Whether an LMS100 answers
    #: requests while it streams is unverified (cola-lms1xx.md, open question 14): a poll
    #: unanswered within ``request_timeout_s`` is counted, and after
    #: :data:`STATUS_POLL_GIVE_UP` in a row the connection polls no more
    status_poll_s: float | None = None
    #: stream mode: decode a copy of a scan telegram this many s before the next scan is due,
    #: so that the real one finds the codec in the CPU caches (:mod:`driver.prewarm`; 0.0005 is
    #: the measured choice for one sensor a process); 0: never
    prewarm_s: float = 0.0

    def __post_init__(self) -> None:
        parse_sensor_url(self.url)  # raises ConfigError
        if self.dialect.lower() not in ("auto", "a", "b"):
            raise ConfigError(f"dialect {self.dialect!r}: use auto, a or b")
        object.__setattr__(self, "dialect", self.dialect.lower())
        if self.mode not in ("stream", "poll"):
            raise ConfigError(f"mode {self.mode!r}: use stream or poll")
        if self.frequency_hz is not None and float(self.frequency_hz) not in VALID_FREQUENCIES:
            raise ConfigError(f"frequency {self.frequency_hz!r} Hz: the LMS1xx runs 25 or 50 Hz")
        if self.resolution_deg is not None and float(self.resolution_deg) not in VALID_RESOLUTIONS:
            raise ConfigError(
                f"resolution {self.resolution_deg!r} deg: the LMS1xx measures 0.25 or 0.5 deg"
            )
        if float(self.step_deg) not in VALID_STEPS:
            raise ConfigError(f"step {self.step_deg!r} deg: use 1, 0.5 or 0.25")
        if self.output_range_deg is not None:
            try:
                start, stop = (float(v) for v in self.output_range_deg)
            except (TypeError, ValueError) as exc:
                raise ConfigError("output range: give (start, stop) in device degrees") from exc
            if not DEVICE_ANGLE_MIN <= start < stop <= DEVICE_ANGLE_MAX:
                raise ConfigError(
                    f"output range {start:g}..{stop:g} deg: need -45 <= start < stop <= 225 "
                    "(device angles, 90 = straight ahead)"
                )
        for name in (
            "request_timeout_s",
            "ready_timeout_s",
            "watchdog_periods",
            "backoff_initial_s",
            "backoff_max_s",
            "connect_timeout_s",
            "ready_poll_s",
            "watchdog_min_s",
        ):
            value = getattr(self, name)
            if not isinstance(value, int | float) or not value > 0 or math.isinf(value):
                raise ConfigError(f"{name} must be a positive number of seconds, got {value!r}")
        if self.backoff_max_s < self.backoff_initial_s:
            raise ConfigError("backoff_max_s must be >= backoff_initial_s")
        if self.output_interval is not None and not 1 <= int(self.output_interval) <= 0xFFFF:
            raise ConfigError("output_interval must be 1..65535 (every n-th scan)")
        if self.poll_interval_s is not None and not self.poll_interval_s > 0:
            raise ConfigError("poll_interval_s must be positive")
        if self.max_attempts is not None and self.max_attempts < 1:
            raise ConfigError("max_attempts must be at least 1")
        p = self.status_poll_s
        if p is not None and not (math.isfinite(p) and p >= 0.1):
            raise ConfigError("status_poll_s must be at least 0.1 s (or None: no poll)")
        if not (math.isfinite(self.prewarm_s) and 0 <= self.prewarm_s <= 0.01):
            raise ConfigError("prewarm_s must be 0 (off) to 0.01 s")

    @property
    def preferred_dialects(self) -> tuple[Dialect, ...]:
        """Probe order: the configured dialect first; auto starts with B on 2112, else A."""
        if self.dialect == "auto":
            url = parse_sensor_url(self.url)
            b_first = url.scheme == "tcp" and url.port == 2112
        else:
            b_first = self.dialect == "b"
        return (Dialect.B, Dialect.A) if b_first else (Dialect.A, Dialect.B)


@dataclass(frozen=True)
class DeviceIdentity:
    """What the sensor says it is and how it is set up (after the start-up)."""

    device_name: str | None
    device_version: str | None
    firmware: str | None
    serial_number: int | None
    scan_frequency_hz: float
    resolution_deg: float
    output_range_deg: tuple[float, float]
    dialect: str  #: "A" or "B"
    output_interval: int = 1  #: every n-th scan is sent


@dataclass(frozen=True)
class SourceStats:
    """The counters every scan source reports (the contract; cumulative over reconnects)."""

    state: str  #: connecting, configuring, waiting_ready, streaming, backoff or stopped
    scans: int = 0
    reconnects: int = 0
    corrupt_telegrams: int = 0
    lost_scans: int = 0
    timeouts: int = 0
    last_error: str | None = None


@dataclass(frozen=True)
class DriverStats(SourceStats):
    """A snapshot of the driver's counters (cumulative over reconnects)."""

    # additions to the contract
    sopas_errors: int = 0
    late_answers: int = 0
    duplicate_scans: int = 0
    device_restarts: int = 0
    connects: int = 0
    #: scans due while no scan came across a reconnect, estimated from the time between the last
    #: scan before it and the first after it (the device's counter restarts with measurement, so
    #: it cannot tell); ``lost_scans`` counts only gaps in the counter within one connection
    outage_scans: int = 0
    #: the last scan's device-status bytes (low byte first), their flag names and the health
    #: they make (``unknown`` before the first scan; see :mod:`driver.health`)
    device_status: tuple[int, int] = (0, 0)
    device_flags: tuple[str, ...] = ()
    device_health: str = "unknown"
    #: scans that carried the flag (the error bit of start-up scans not counted)
    device_error_scans: int = 0
    contamination_warning_scans: int = 0
    contamination_error_scans: int = 0
    #: bytes from the sensor that were no telegram (skipped by the codec), counted as they
    #: come, on every connection; ``unframed_bytes``: bytes of this connection that began a
    #: frame that has not ended yet (a frame that never ends shows here until its 64 KiB bound)
    garbage_bytes: int = 0
    unframed_bytes: int = 0
    #: the last STlms answer while streaming (see ``status_poll_s``; None before one): device
    #: state (7 = ready for measurement) and its name, the temperature flag (True: within
    #: range), the device clock ("dd.mm.yyyy hh:mm:ss" as sent)
    stlms_state: int | None = None
    stlms_state_name: str | None = None
    stlms_temperature_ok: bool | None = None
    stlms_clock: str | None = None
    #: the three values after the date, as sent (meaning unknown: cola-lms1xx.md open question 2)
    stlms_extra: tuple[int, ...] = ()
    #: STlms polls sent, answered, unanswered (given up), and answers with a state other than 7
    stlms_polls: int = 0
    stlms_answers: int = 0
    stlms_unanswered: int = 0
    stlms_not_measuring: int = 0
    #: warm-ups of the codec run before a scan was due, and scans that came first (see
    #: ``DriverConfig.prewarm_s``)
    prewarm_runs: int = 0
    prewarm_missed: int = 0


class Backoff:
    """Bounded, jittered exponential backoff: delay n is ``min(max, initial * 2**n)`` times a
    factor drawn uniformly from [0.5, 1] (never zero, never above ``max``)."""

    def __init__(self, initial: float, maximum: float, rng: random.Random | None = None) -> None:
        self.initial = initial
        self.maximum = maximum
        self.rng = rng or random.Random()
        self.failures = 0

    def next_delay(self) -> float:
        base = min(self.maximum, self.initial * (2.0 ** min(self.failures, 60)))
        self.failures += 1
        return base * self.rng.uniform(0.5, 1.0)

    def reset(self) -> None:
        self.failures = 0


#: every uint16 value, for the per-(scale, offset) range tables of :class:`_Converter`
_ALL_U16 = np.arange(65536, dtype=np.uint16)
#: every uint16 value as float32 (the intensity table: float32(v) for raw v)
_ALL_F32 = _ALL_U16.astype(np.float32)
_EMPTY_F32 = np.zeros(0, np.float32)
_F64X2 = struct.Struct("dd")
_SCAN_FIELDS = frozenset(f.name for f in fields(Scan))
#: the Scan fields that have a plain default (range_min, range_max, ...)
_SCAN_DEFAULTS = {f.name: f.default for f in fields(Scan) if f.default is not MISSING}


def _new_scan(**values: Any) -> Scan:
    """``Scan(**values)`` without the frozen ``__init__``'s per-field ``object.__setattr__``
    (fields and defaults taken from the dataclass, so a new field is never left out: then the
    real constructor runs)."""
    d = {**_SCAN_DEFAULTS, "_angles": [], **values}
    if d.keys() != _SCAN_FIELDS:
        return Scan(**values)
    return fast_new(Scan, d)


class _Converter:
    """ScanData (raw, device units) -> :class:`~driver.scan.Scan` (m, rad, s) for one step."""

    def __init__(self, step_deg: float) -> None:
        self.step = round(step_deg * 10000)
        self._lut_key = b""
        self._lut = _EMPTY_F32
        self._angles_key: tuple[float, float, int] | None = None
        self._angles = np.zeros(0)

    def _beam_angles(self, angle_min: float, increment: float, n: int) -> np.ndarray:
        """``(n,)`` float64 rad, read-only, exactly :attr:`Scan.angles`; one array per geometry,
        shared by its scans (so the segmenter's per-geometry cache sees the same object)."""
        key = (angle_min, increment, n)
        if key != self._angles_key:
            a = beam_angles(angle_min, increment, n)
            a.flags.writeable = False
            self._angles, self._angles_key = a, key
        return self._angles

    def _ranges_lut(self, scale: float, offset: float) -> np.ndarray | None:
        """``(65536,)`` float32: the range in m of every raw uint16 distance, NaN at 0.

        Each entry is computed exactly as the per-scan arithmetic would (uint16 -> float32 times
        the float32 factor, plus the float32 offset), so one ``take`` gives bit-identical ranges
        with one numpy operation instead of four (cheaper on a cold cache). Built once per
        (scale, offset); keyed by their bits, so -0.0 and NaN factors are told apart. ``None``
        for factors whose table would overflow float32 (the caller computes per beam then).
        """
        key = _F64X2.pack(scale, offset)
        if key != self._lut_key:
            if not abs(scale) * 65.535 + abs(offset) < 1e38:  # NaN and inf fail too
                return None
            lut = _ALL_U16 * np.float32(scale * 0.001)
            if offset:
                lut += np.float32(offset)
            lut[0] = np.nan
            lut.flags.writeable = False
            self._lut, self._lut_key = lut, key
        return self._lut

    def decimation(self, native_step: int) -> int:
        if native_step <= 0:
            raise DeviceError(f"scan with a beam step of {native_step} (1/10000 deg)")
        n, rem = divmod(self.step, native_step)
        if n < 1 or rem:
            raise ConfigError(
                f"output step {self.step / 1e4:g} deg needs a scan resolution that divides it; "
                f"the sensor scans at {native_step / 1e4:g} deg (set the resolution or the step)"
            )
        return n

    def convert(
        self, data: Any, *, stamp: float, scan_time: float, clock_scale: float, seq: int
    ) -> Scan:
        dist = data.channel("DIST1")
        if dist is None:
            dists = [c for c in data.channels16 if c.name.startswith("DIST")]
            if not dists:
                raise DeviceError("scan without a DIST channel (check LMDscandatacfg)")
            dist = dists[0]
        n = self.decimation(int(dist.step))
        raw = dist.values[::n] if n > 1 else dist.values
        metres = dist.metres if n == 1 else None  # the decoder's, by the same arithmetic
        lut = (
            self._ranges_lut(float(dist.scale), float(dist.offset))
            if metres is None and raw.dtype == np.uint16
            else None
        )
        if metres is not None:
            ranges = metres
        elif lut is not None:
            ranges = lut.take(raw)
        else:  # a channel built by hand (other integer types), odd factors: per beam
            ranges = raw * np.float32(float(dist.scale) * 0.001)
            if ranges.dtype != np.float32:
                ranges = ranges.astype(np.float32)
            if dist.offset:
                ranges += np.float32(dist.offset)
            ranges[raw == 0] = np.nan
        ranges.flags.writeable = False
        intensities = None
        rssi = data.channel("RSSI1")
        if rssi is not None and rssi.values.shape[0] == dist.values.shape[0]:
            inten = rssi.values[::n] if n > 1 else rssi.values
            # uint8/uint16 -> float32 is exact: the same ``take`` as the ranges, from a table
            if inten.dtype == np.uint8 or inten.dtype == np.uint16:
                intensities = _ALL_F32.take(inten)
            else:
                intensities = inten.astype(np.float32)
            intensities.flags.writeable = False
        freq = int(data.scan_frequency)
        period = (100.0 / freq if freq > 0 else 0.02) * clock_scale
        mf = int(data.measurement_frequency)
        beam_dt = (1.0 / (mf * 100.0) if mf > 0 else period * dist.step / 3_600_000) * clock_scale
        status = tuple(int(v) for v in data.device_status)
        angle_min = math.radians(dist.start_angle / 10000.0 - 90.0)
        angle_increment = math.radians(dist.step * n / 10000.0)
        return _new_scan(
            ranges=ranges,
            angle_min=angle_min,
            angle_increment=angle_increment,
            _angles=[self._beam_angles(angle_min, angle_increment, int(ranges.shape[0]))],
            stamp=stamp,
            scan_time=scan_time,
            time_increment=beam_dt * n,
            scan_period=period,
            device_time_us=int(data.time_since_startup_us),
            scan_counter=int(data.scan_counter),
            telegram_counter=int(data.telegram_counter),
            serial_number=int(data.serial_number),
            device_status=(status[0], status[1]) if len(status) == 2 else (0, 0),
            intensities=intensities,
            seq=seq,
        )


class Lms100:
    """One LMS1xx sensor. Build with :meth:`open`; iterate :meth:`scans` or :meth:`run` a
    callback; :meth:`stop` from any thread; :meth:`close` (or the ``with`` block) ends it all.

    ``trace`` (optional) sees every received telegram and protocol issue with its receive time;
    ``on_bytes`` every chunk read from (``"rx"``) or written to (``"tx"``) the sensor with its host
    time, on every connection (``scanseg record`` uses it).
    """

    def __init__(
        self,
        config: DriverConfig,
        *,
        trace: TelegramHook | None = None,
        on_bytes: BytesHook | None = None,
        rng: random.Random | None = None,
    ) -> None:
        self.config = config
        self.trace = trace
        self.on_bytes = on_bytes
        self._url = parse_sensor_url(config.url)
        self._stop = threading.Event()
        self._io = threading.RLock()
        self._backoff = Backoff(config.backoff_initial_s, config.backoff_max_s, rng)
        self._converter = _Converter(config.step_deg)
        self._clock = ClockFilter()
        self._transport: Transport | None = None
        self._channel: ColaChannel | None = None
        self._session: Lms100Session | None = None
        self._identity: DeviceIdentity | None = None
        self._state = "connecting"
        #: the dialect the sensor last answered the probe in; with ``dialect = auto`` it is probed
        #: first on reconnects (one probe instead of a timeout and a second probe)
        self._dialect_seen: Dialect | None = None
        self._subscribed = False
        self._closed = False
        self._failures_in_row = 0
        self._retry_at = 0.0  # monotonic time of the next attempt
        # per-connection scan tracking
        self._last_counter: int | None = None
        self._last_scan_mono = 0.0
        self._last_scan_any: float | None = None  # monotonic time of the last scan, any connection
        self._outage = 0
        self._got_scan = False
        self._conn_scans = 0  # scans accepted on this connection
        self._next_poll = 0.0
        self._period_s = 0.02
        warm = config.prewarm_s and config.mode == "stream"  # see DriverConfig.prewarm_s
        self._prewarm = Prewarm(config.prewarm_s, 0.04) if warm else None
        self._health = DeviceHealth()
        #: perf_counter times (read done, parse start, converted) of the scan returned last:
        #: ``parse start - read done`` is how long its bytes waited in the process, ``converted
        #: - parse start`` the codec plus the conversion to a Scan (the pipeline's stages)
        self.last_scan_timing = (0.0, 0.0, 0.0)
        # cumulative counters
        self._scans = 0
        self._reconnects = 0
        self._corrupt_done = 0  # from channels already closed
        self._timeouts_done = 0
        self._sopas_done = 0
        self._late_done = 0
        self._garbage_done = 0
        self._watchdog_timeouts = 0
        # the STlms poll while streaming (see DriverConfig.status_poll_s)
        self._stlms: DeviceStatus | None = None
        self._stlms_polls = 0
        self._stlms_answers = 0
        self._stlms_unanswered = 0
        self._stlms_unanswered_row = 0
        self._stlms_not_measuring = 0
        self._stlms_sent = 0.0  # monotonic time of the poll waiting for its answer
        self._stlms_next = 0.0  # monotonic time of the next poll
        self._lost = 0
        self._duplicates = 0
        self._restarts = 0
        self._connects = 0
        self._last_error: str | None = None

    # --- construction ---------------------------------------------------------------------

    @classmethod
    def open(
        cls,
        config: DriverConfig | str,
        *,
        trace: TelegramHook | None = None,
        on_bytes: BytesHook | None = None,
        rng: random.Random | None = None,
        **kwargs: Any,
    ) -> Lms100:
        """Connect and start streaming (see the module docstring for what fails here)."""
        if isinstance(config, str):
            config = DriverConfig(url=config, **kwargs)
        elif kwargs:
            config = replace(config, **kwargs)
        sensor = cls(config, trace=trace, on_bytes=on_bytes, rng=rng)
        sensor.connect()
        return sensor

    def connect(self) -> None:
        """The first connection + start-up attempt (what :meth:`open` does after construction).

        Build with ``Lms100(config)`` and call this in the acquisition thread when another
        thread must be able to :meth:`stop` a start-up that is still waiting (for a sensor that
        is spinning up, say); the start-up then ends within about 0.1 s.
        """
        try:
            with self._io:
                if self._session is None and not self._closed and not self._stop.is_set():
                    self._attempt()
        except BaseException:
            self.close()
            raise

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    # --- public state -----------------------------------------------------------------------

    @property
    def identity(self) -> DeviceIdentity | None:
        return self._identity

    @property
    def stats(self) -> DriverStats:
        ch = self._channel
        live = ch.stats if ch is not None else None
        st, warm, h = self._stlms, self._prewarm, self._health.snapshot()
        return DriverStats(
            state=self._state,
            scans=self._scans,
            reconnects=self._reconnects,
            corrupt_telegrams=self._corrupt_done + (live.protocol_issues if live else 0),
            lost_scans=self._lost,
            timeouts=self._timeouts_done + self._watchdog_timeouts + (live.timeouts if live else 0),
            last_error=self._last_error,
            sopas_errors=self._sopas_done + (live.sopas_errors if live else 0),
            late_answers=self._late_done + (live.late_answers if live else 0),
            duplicate_scans=self._duplicates,
            device_restarts=self._restarts,
            connects=self._connects,
            outage_scans=self._outage,
            device_status=h.status,
            device_flags=h.flags,
            device_health=h.health,
            device_error_scans=h.error_scans,
            contamination_warning_scans=h.contamination_warning_scans,
            contamination_error_scans=h.contamination_error_scans,
            garbage_bytes=self._garbage_done + (ch.conn.stats.garbage_bytes if ch else 0),
            unframed_bytes=ch.conn.unframed if ch is not None else 0,
            stlms_state=None if st is None else st.state,
            stlms_state_name=None if st is None else st.state_name,
            stlms_temperature_ok=None if st is None else st.temperature_ok,
            stlms_clock=None if st is None else f"{st.date} {st.time}",
            stlms_extra=() if st is None else st.extra,
            stlms_polls=self._stlms_polls,
            stlms_answers=self._stlms_answers,
            stlms_unanswered=self._stlms_unanswered,
            stlms_not_measuring=self._stlms_not_measuring,
            prewarm_runs=warm.runs if warm is not None else 0,
            prewarm_missed=warm.missed if warm is not None else 0,
        )

    def clock_jitter(self) -> JitterStats:
        """Arrival jitter against the clock filter's estimate (see :mod:`driver.clock`)."""
        return self._clock.jitter()

    # --- control ----------------------------------------------------------------------------

    def stop(self) -> None:
        """Ask :meth:`scans` / :meth:`run` to end (thread-safe, returns at once)."""
        self._stop.set()

    def close(self) -> None:
        """Stop, then the clean stop on the wire (``sEN LMDscandata 0``, ...) and close."""
        self._stop.set()
        with self._io:
            self._teardown(clean=True)
            self._state = "stopped"
            self._closed = True

    def run(self, callback: Callable[[Scan], object]) -> None:
        """Call ``callback(scan)`` for each scan until :meth:`stop` (blocks)."""
        for scan in self.scans():
            callback(scan)

    def scans(self) -> Iterator[Scan]:
        """Scans until :meth:`stop` or :meth:`close`; reconnects inside when ``reconnect``."""
        try:
            while not self._stop.is_set():
                with self._io:
                    if self._closed:
                        return
                    scan = self._step()
                if scan is not None:
                    yield scan
        finally:
            if self._stop.is_set():
                with self._io:
                    self._teardown(clean=True)
                    self._state = "stopped"

    # --- the loop ---------------------------------------------------------------------------

    def _step(self) -> Scan | None:
        """One bit of progress: connect, wait, or read up to one scan."""
        if self._session is None:
            wait = self._retry_at - time.monotonic()
            if wait > 0:
                self._state = "backoff"
                self._stop.wait(min(wait, 0.1))
                return None
            self._attempt()
            return None
        return self._guarded(self._read_scan)

    def _attempt(self) -> None:
        """One connection + start-up attempt; failures go to :meth:`_fail` (fatal ones raise)."""
        if self._connects > 0:
            self._reconnects += 1
        self._connects += 1
        self._guarded(self._connect)

    def _guarded(self, step: Callable[[], _T]) -> _T | None:
        """``step()``; a fatal error stops the driver and raises, others go to :meth:`_fail`."""
        try:
            return step()
        except FATAL_ERRORS as exc:
            self._last_error = f"{type(exc).__name__}: {exc}"
            self._teardown(clean=False)
            self._state = "stopped"
            self._stop.set()
            raise
        except (ScansegError, OSError) as exc:
            self._fail(exc)
            return None

    def _fail(self, exc: BaseException) -> None:
        stopping = self._stop.is_set()
        self._teardown(clean=False)
        if stopping:
            return
        self._last_error = f"{type(exc).__name__}: {exc}"
        self._failures_in_row += 1
        limit = self.config.max_attempts
        if not self.config.reconnect or (limit is not None and self._failures_in_row >= limit):
            self._state = "stopped"
            self._stop.set()
            raise exc
        delay = self._backoff.next_delay()
        self._retry_at = time.monotonic() + delay
        self._state = "backoff"
        where = self._url.describe()
        text = str(exc) if where in str(exc) else f"{where}: {exc}"
        log.warning("%s; reconnecting in %.2f s", text, delay)

    def _teardown(self, *, clean: bool) -> None:
        """Close the connection; with ``clean`` first unsubscribe (and LMCstopmeas if asked)."""
        session, ch, transport = self._session, self._channel, self._transport
        self._session = None
        if ch is not None:
            ch.abandon_request()  # an STlms poll must not block the clean stop's requests
            if clean and session is not None:
                try:
                    session.shutdown(
                        streaming=self._subscribed,
                        stop_measurement=self.config.stop_measurement,
                        password=self.config.password,
                    )
                except (ScansegError, OSError) as exc:  # pragma: no cover - shutdown is lenient
                    log.info("clean stop failed: %s", exc)
            self._corrupt_done += ch.stats.protocol_issues
            self._timeouts_done += ch.stats.timeouts
            self._sopas_done += ch.stats.sopas_errors
            self._late_done += ch.stats.late_answers
            self._garbage_done += ch.conn.stats.garbage_bytes
        self._channel = None
        self._transport = None
        self._subscribed = False
        if transport is not None:
            transport.close()

    def _open_session(self, dialect: Dialect) -> Lms100Session:
        """Open the transport and a channel speaking ``dialect`` on it; keep all three."""
        cfg = self.config
        transport = make_transport(self._url, connect_timeout=cfg.connect_timeout_s)
        self._transport = transport
        transport.open()
        ch = ColaChannel(
            transport,
            dialect,
            request_timeout_s=cfg.request_timeout_s,
            stop_event=self._stop,
            on_telegram=self.trace,
            on_bytes=self.on_bytes,
        )
        self._channel = ch
        self._session = Lms100Session(ch)
        return self._session

    def _connect(self) -> None:
        cfg = self.config
        self._state = "connecting"
        order, seen = cfg.preferred_dialects, self._dialect_seen
        if cfg.dialect == "auto" and seen is not None:  # the dialect last seen first
            order = (seen, *(d for d in order if d is not seen))
        session = self._open_session(order[0])
        log.info("connected to %s", self._url.describe())
        forced = {"a": Dialect.A, "b": Dialect.B}.get(cfg.dialect)
        got, _ = session.probe_dialect(order, cfg.request_timeout_s)
        self._dialect_seen = got
        if forced is not None and got is not forced:
            if not cfg.switch_dialect:
                raise DialectMismatchError(
                    f"the sensor speaks CoLa-{got.value}, not CoLa-{forced.value} as configured "
                    "(use dialect auto, or ask for the switch)"
                )
            session.switch_dialect(forced, cfg.password)
            self._teardown(clean=False)
            session = self._open_session(forced)
            got, _ = session.probe_dialect((forced,), cfg.request_timeout_s)
        self._configure(session, got)

    def _configure(self, session: Lms100Session, dialect: Dialect) -> None:
        cfg = self.config
        self._state = "configuring"
        if dialect is Dialect.A:  # its scan decoder compiled (or loaded) now, not at scan 1
            from driver.cola.a_to_b import warm

            log.debug("CoLa-A scan decoder ready in %.2f s", warm())
        session.login(cfg.password)
        ident = session.read_optional_text("DeviceIdent")
        firmware = session.read_optional_text("FirmwareVersion")
        scancfg = session.read_scan_config()
        # what is not asked for stays as the device has it
        f = scancfg.frequency if cfg.frequency_hz is None else round(cfg.frequency_hz * 100)
        r = scancfg.resolution if cfg.resolution_deg is None else round(cfg.resolution_deg * 1e4)
        if (f, r) != (scancfg.frequency, scancfg.resolution):
            log.info(
                "setting the scan configuration to %g Hz / %g deg (was %g Hz / %g deg)",
                f / 100,
                r / 10000,
                scancfg.frequency_hz,
                scancfg.resolution_deg,
            )
            session.set_scan_config(f, r)
            scancfg = session.read_scan_config()
        if cfg.output_range_deg is not None:
            start, stop = (round(v * 10000) for v in cfg.output_range_deg)
            session.set_output_range(scancfg.resolution, start, stop)
        out_range = session.read_output_range()
        # the output step must fit the scan (checked again on every scan's channel header)
        self._converter.decimation(scancfg.resolution)
        interval = self._output_interval(scancfg, out_range.degrees, dialect)
        session.set_scan_data_config(
            ScanDataConfig(
                remission=cfg.rssi,
                remission_16bit=cfg.rssi and cfg.rssi_16bit,
                time=cfg.time_block,
                output_interval=interval,
            )
        )
        if cfg.save_config:
            session.save_parameters()
            log.info("parameters saved to the sensor's EEPROM (mEEwriteall)")
        session.start_measurement()
        session.logout()
        self._state = "waiting_ready"
        session.wait_ready(cfg.ready_timeout_s, poll_interval=cfg.ready_poll_s)
        self._identity = DeviceIdentity(
            device_name=ident[0] if ident else None,
            device_version=ident[1] if ident and len(ident) > 1 else None,
            firmware=firmware[0] if firmware else None,
            serial_number=self._identity.serial_number if self._identity else None,
            scan_frequency_hz=scancfg.frequency_hz,
            resolution_deg=scancfg.resolution_deg,
            output_range_deg=out_range.degrees,
            dialect=dialect.value,
            output_interval=interval,
        )
        self._period_s = interval / scancfg.frequency_hz if scancfg.frequency > 0 else 0.04
        if cfg.mode == "stream":
            session.subscribe_scans(True)
            self._subscribed = True
        self._last_counter = None
        self._got_scan = False
        self._conn_scans = 0
        if self._prewarm is not None:
            self._prewarm.restart(self._period_s)
        self._last_scan_mono = time.monotonic()
        self._next_poll = 0.0
        self._stlms_next = time.monotonic() + float(cfg.status_poll_s or 0.0)
        self._stlms_unanswered_row = 0
        self._state = "streaming"
        log.info(
            "streaming from %s: %s %s, firmware %s, CoLa-%s, %g Hz / %g deg, every %d. scan",
            self._url.describe(),
            self._identity.device_name or "LMS1xx",
            self._identity.device_version or "",
            self._identity.firmware or "?",
            dialect.value,
            scancfg.frequency_hz,
            scancfg.resolution_deg,
            interval,
        )

    def _output_interval(
        self, scancfg: ScanConfig, out_range: tuple[float, float], dialect: Dialect
    ) -> int:
        cfg = self.config
        if cfg.output_interval is not None:
            return int(cfg.output_interval)
        baud = self._transport.baudrate if self._transport is not None else None
        if baud is None:
            return 1
        beams = int((out_range[1] - out_range[0]) / scancfg.resolution_deg) + 1
        size = scan_bytes_estimate(
            beams,
            dialect_b=dialect is Dialect.B,
            rssi_bits=(16 if cfg.rssi_16bit else 8) if cfg.rssi else 0,
        )
        n = output_interval_for_link(baud, scancfg.frequency_hz, size)
        log.info(
            "serial link at %d bit/s: ~%d bytes per scan, sending every %d. scan (%.1f Hz)",
            baud,
            size,
            n,
            scancfg.frequency_hz / n,
        )
        return n

    # --- scans ------------------------------------------------------------------------------

    def _watchdog_limit(self) -> float:
        limit = max(self.config.watchdog_periods * self._period_s, self.config.watchdog_min_s)
        if not self._got_scan:
            limit += self.config.first_scan_timeout_s
        return limit

    def _read_scan(self) -> Scan | None:
        ch = self._channel
        assert ch is not None and self._session is not None
        if self.config.mode == "poll":
            return self._poll_scan()
        if self.config.status_poll_s is not None:
            self._poll_status(ch)
        limit = self._watchdog_limit()
        left = self._last_scan_mono + limit - time.monotonic()
        timeout = min(max(left, 0.0), 0.1)
        warm = self._prewarm
        if warm is not None and (due := warm.due()) is not None:
            # a socket wait ends on a whole ms (CPython's poll(2) rounds up): wake up to
            # _WAIT_TICK_S early and warm up then, so the lead is prewarm_s to prewarm_s + 1 ms
            wait = due - time.perf_counter()
            if wait > _WAIT_TICK_S:
                timeout = min(timeout, wait - _WAIT_TICK_S)
            else:
                self._warm_up(warm)
        ev = ch.next_event(timeout)
        if ev is None:
            # only what is not in the socket counts as silence: after the thread was held off
            # the CPU past the limit, the scans sent meanwhile are read first
            if left <= 0:
                self._watchdog_timeouts += 1
                raise ColaTimeoutError(f"no scan for {limit:.2f} s (watchdog)")
            return None
        tel, t = ev
        if tel.name != "LMDscandata":
            log.debug("event %s", tel.command)
            return None
        scan = self._accept(tel, t)
        if scan is not None:
            t_read, t_parse, _ = ch.last_event_timing
            self.last_scan_timing = (t_read, t_parse, time.perf_counter())
            if warm is not None:
                self._warm_step(warm.arrived, t_read, tel, ch.dialect)
        return scan

    def _warm_up(self, warm: Prewarm) -> None:
        """Run the scan path once on the kept telegram (see :mod:`driver.prewarm`)."""
        conv = self._converter
        self._warm_step(
            warm.run,
            time.perf_counter(),
            lambda d: conv.convert(d, stamp=0.0, scan_time=0.0, clock_scale=1.0, seq=0),
        )

    def _warm_step(self, step: Callable[..., None], *args: Any) -> None:
        """``step(*args)`` of the warm-up; a failure never costs a scan: it is logged and the
        warm-up is off for this connection."""
        try:
            step(*args)
        except Exception as exc:
            log.warning("prewarm failed, off for this connection: %s", exc)
            assert self._prewarm is not None  # only the warm-up calls this
            self._prewarm.off = True

    def _poll_status(self, ch: ColaChannel) -> None:
        """Start, collect or give up the STlms poll; never waits (the scans stream on)."""
        now = time.monotonic()
        if ch.outstanding is not None:
            ans = ch.take_answer()
            if ans is not None:
                self._stlms_status(ans)
            elif now - self._stlms_sent > self.config.request_timeout_s:
                ch.abandon_request()
                self._stlms_unanswered += 1
                self._stlms_unanswered_row += 1
                if self._stlms_unanswered_row >= STATUS_POLL_GIVE_UP:
                    self._stlms_next = math.inf  # until the next connection
                    log.warning(
                        "the sensor answered none of %d STlms polls while streaming; no more "
                        "polls on this connection",
                        self._stlms_unanswered_row,
                    )
            return
        if now >= self._stlms_next and self._subscribed and self._got_scan:
            ch.start_request(request_read("STlms"))
            self._stlms_polls += 1
            self._stlms_sent = now
            self._stlms_next = now + float(self.config.status_poll_s or math.inf)

    def _stlms_status(self, ans: Telegram) -> None:
        try:
            st = DeviceStatus.from_answer(ans)
        except (DeviceError, SopasError) as exc:
            self._stlms_unanswered += 1
            log.info("STlms while streaming: %s", exc)
            return
        self._stlms_answers += 1
        self._stlms_unanswered_row = 0
        prev = self._stlms
        self._stlms = st
        if st.state != 7:
            self._stlms_not_measuring += 1
            if prev is None or prev.state != st.state:
                log.warning(
                    "the device left state 7 while streaming: STlms %d (%s)",
                    st.state,
                    st.state_name,
                )
        elif prev is not None and prev.state != 7:
            log.info("the device is back in STlms state 7 (ready for measurement)")
        if not st.temperature_ok and (prev is None or prev.temperature_ok):
            log.warning("the device reports its temperature out of range (STlms)")

    def _poll_scan(self) -> Scan | None:
        assert self._session is not None and self._channel is not None
        now = time.monotonic()
        if now < self._next_poll:
            self._stop.wait(min(self._next_poll - now, 0.1))
            return None
        interval = self.config.poll_interval_s or self._period_s
        self._next_poll = now + interval
        limit = self._watchdog_limit() + interval
        tel = self._session.poll_scan()
        while self._channel.events:  # events are not expected while polling; drop them
            self._channel.events.popleft()
        scan = self._accept(tel, self._channel.answer_time)
        # the same scan again and again: the device stopped measuring (asked after the poll, so
        # a poller held off the CPU for a while is not taken for a silent device)
        if scan is None and time.monotonic() - self._last_scan_mono > limit:
            self._watchdog_timeouts += 1
            raise ColaTimeoutError(f"no new scan for {limit:.2f} s (polling)")
        return scan

    def _accept(self, tel: Telegram, stamp: float) -> Scan | None:
        if not tel.args or not hasattr(tel.args[0], "channels16"):
            raise DeviceError(f"{tel.command} without scan data")
        data = tel.args[0]
        counter = int(data.scan_counter)
        expected = self._identity.output_interval if self._identity else 1
        now = time.monotonic()
        if self._last_counter is None and self._last_scan_any is not None and self._period_s > 0:
            # the first scan after a reconnect: what was due in between is the outage
            missed = max(0, round((now - self._last_scan_any) / self._period_s) - 1)
            if missed and self.config.mode == "stream":
                self._outage += missed
                log.info("about %d scan(s) missed while reconnecting", missed)
        if self._last_counter is not None:
            delta = (counter - self._last_counter) & 0xFFFF
            if delta == 0:
                self._duplicates += 1
                if self.config.mode == "stream":
                    log.debug("duplicate scan %d dropped", counter)
                return None
            if delta >= 0x8000:
                self._restarts += 1
                log.warning(
                    "scan counter went back from %d to %d: the sensor restarted",
                    self._last_counter,
                    counter,
                )
            elif self.config.mode == "stream" and delta > expected:
                lost = max(0, round(delta / expected) - 1)
                self._lost += lost
                if lost:
                    log.info("%d scan(s) lost before scan %d", lost, counter)
        self._last_counter = counter
        sample = self._clock.update(
            int(data.time_since_startup_us), stamp, int(data.time_of_transmission_us)
        )
        scan = self._converter.convert(
            data,
            stamp=stamp,
            scan_time=sample.scan_time,
            clock_scale=self._clock.scale(),
            seq=self._scans,
        )
        self._health.update(scan.device_status, self._conn_scans)
        self._scans += 1
        self._conn_scans += 1
        self._last_scan_mono = self._last_scan_any = now
        if not self._got_scan:
            self._got_scan = True
            self._failures_in_row = 0
            self._backoff.reset()
            if self._identity is not None and self._identity.serial_number != scan.serial_number:
                self._identity = replace(self._identity, serial_number=scan.serial_number)
        return scan


__all__ = [
    "Backoff",
    "DeviceIdentity",
    "DialectMismatchError",
    "DriverConfig",
    "DriverStats",
    "Lms100",
]
