"""Settings of ``scanseg serve``: a TOML file (``--config``) below ``SCANSEG_*`` variables below
flags.

:mod:`service.cli.main` already turns ``SCANSEG_<OPTION>`` into argparse defaults, and every
``serve`` option defaults to ``None``, so an option that is still ``None`` after parsing was set
neither by a flag nor by a variable: only then does the file's value apply, and after it the
built-in default. The file may describe several sensors (``[[sensor]]`` tables), each with its own
pipeline and key prefix, all on one zenoh session::

    allow_config_writes = false       # the <prefix>/config queryable is read-only
    log_format = "text"               # or "json"
    # cpu_latency_us = 0              # hold a CPU idle exit-latency limit (µs) while running

    [zenoh]                           # either a zenoh JSON5 file, used as is ...
    # config = "/etc/scanseg/zenoh.json5"
    mode = "peer"                     # ... or mode and endpoints
    listen = ["tcp/127.0.0.1:7447"]
    connect = []

    [[sensor]]
    name = "front"                    # keys under scanseg/front (or prefix = "...")
    url = "tcp://192.168.0.1:2111"
    dialect = "auto"                  # auto | a | b
    frequency = 50                    # Hz, written to the device only if different
    resolution = 0.5                  # deg, same
    step = 1.0                        # deg between output beams (1.0, 0.5, 0.25)
    method = "hybrid"                 # segmentation method
    publish_scans = true              # also publish <prefix>/scan
    watchdog_periods = 25             # reconnect after this many scan periods without a scan
    queue = 8                         # scans waiting for the segmenter at most (newest kept)
    handoff = "inline"                # inline: the reading thread segments; thread: a worker
    status_poll = 10.0                # s between STlms polls while streaming (0: none)
    prewarm_ms = 0.0                  # warm the codec this long before a scan is due (0: off)
    [sensor.ros2]                     # optional: a ROS 2 node (rmw_zenoh) with /scan, /lines
    node = "front_lidar"              # keys of service.ros2.Ros2Config
    [sensor.foxglove]                 # optional: a Foxglove websocket server
    port = 8765                       # host, port, frame_id, scan_topic, lines_topic, line_width

With one sensor, top-level ``[ros2]`` / ``[foxglove]`` tables work too, and so do the flags
``--ros2`` and ``--foxglove [PORT]``.

Sensor flags (``--sensor``, ``--name``) address the one sensor of a file with a single sensor (or
make one); with several ``[[sensor]]`` tables they are a usage error. Device flags
(``--frequency``, ``--resolution``, ``--step``, ``--dialect``, ``--method``) apply to every sensor.
"""

from __future__ import annotations

import math
import os
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from typing import Any

from scanseg.errors import ConfigError
from service import schema
from service.cpu_latency import CpuLatencyRequest
from service.zenoh_config import MODES, ZenohSettings, settings_from_args

DIALECTS = ("auto", "a", "b")
FREQUENCIES_HZ = (25.0, 50.0)
RESOLUTIONS_DEG = (0.25, 0.5)
STEPS_DEG = (0.25, 0.5, 1.0)
LOG_FORMATS = ("text", "json")
DEFAULT_NAME = "lms100"
DEFAULT_METHOD = "hybrid"

_TOP_KEYS = {
    "allow_config_writes",
    "log_format",
    "cpu_latency_us",
    "zenoh",
    "sensor",
    "ros2",
    "foxglove",
}
_ZENOH_KEYS = {"config", "mode", "listen", "connect", "multicast", "lease_ms"}
_NUMBER = (int, float)
#: ``[[sensor]]`` key -> (:class:`SensorSettings` field, the TOML types it takes)
_SENSOR_FIELDS: dict[str, tuple[str, type | tuple[type, ...]]] = {
    "name": ("name", str),
    "url": ("url", str),
    "prefix": ("prefix", str),
    "dialect": ("dialect", str),
    "frequency": ("frequency_hz", _NUMBER),
    "resolution": ("resolution_deg", _NUMBER),
    "step": ("step_deg", _NUMBER),
    "method": ("method", str),
    "password": ("password", str),
    "publish_scans": ("publish_scans", bool),
    "watchdog_periods": ("watchdog_periods", _NUMBER),
    "queue": ("queue", int),
    "handoff": ("handoff", str),
    "status_poll": ("status_poll_s", _NUMBER),
    "prewarm_ms": ("prewarm_ms", _NUMBER),
}
_SENSOR_KEYS = {*_SENSOR_FIELDS, "ros2", "foxglove"}
#: the [[sensor]] keys that serve also takes as a flag for every sensor
_DEVICE_FLAGS = (
    "dialect",
    "frequency",
    "resolution",
    "step",
    "method",
    "handoff",
    "status_poll",
    "prewarm_ms",
)
_FOXGLOVE_KEYS = {"host", "port", "frame_id", "scan_topic", "lines_topic", "line_width"}
#: scan periods without a scan before serve's driver reconnects (the driver's own default is 5:
#: on a loaded host a 100 ms stall then costs a reconnect and the scans buffered in the socket;
#: 25 is 0.5 s at 50 Hz)
DEFAULT_WATCHDOG_PERIODS = 25.0
#: scans that may wait for the segmentation worker (the oldest is dropped, counted, beyond)
DEFAULT_QUEUE = 8
#: inline: the reading thread segments and publishes; thread: a worker behind a mailbox
HANDOFFS = ("inline", "thread")
#: s between the device-status (STlms) polls while streaming; 0 turns them off
DEFAULT_STATUS_POLL_S = 10.0
#: ms before a scan is due to decode a copy of a scan telegram (driver.prewarm); 0 turns it off.
#: Off by default: with one sensor 0.5 ms cut the over-the-floor p50 by ~0.2 ms for ~1 % of a
#: core more, with three in one process it made p50, p99 and CPU worse (README, Performance)
DEFAULT_PREWARM_MS = 0.0
#: the Foxglove websocket port of ``--foxglove`` without a number (the Foxglove app's default)
FOXGLOVE_DEFAULT_PORT = 8765


@dataclass(frozen=True)
class SensorSettings:
    """One sensor and its pipeline. ``frequency_hz`` / ``resolution_deg`` of ``None`` keep the
    device's configuration; ``password`` (the device login) never appears in logs or status."""

    name: str = DEFAULT_NAME
    url: str | None = None
    prefix: str = ""
    dialect: str = "auto"
    frequency_hz: float | None = None
    resolution_deg: float | None = None
    step_deg: float = 1.0
    method: str = DEFAULT_METHOD
    publish_scans: bool = True
    password: str | None = field(default=None, repr=False)
    ros2: Mapping[str, Any] | None = None
    foxglove: Mapping[str, Any] | None = None
    watchdog_periods: float = DEFAULT_WATCHDOG_PERIODS
    queue: int = DEFAULT_QUEUE
    handoff: str = "inline"
    status_poll_s: float = DEFAULT_STATUS_POLL_S
    prewarm_ms: float = DEFAULT_PREWARM_MS

    def __post_init__(self) -> None:
        schema.validate_name(self.name)
        w = self.watchdog_periods
        if not (math.isfinite(w) and 2.0 <= w <= 1000.0):
            raise ConfigError(f"sensor {self.name}: watchdog_periods {w!r}: use 2..1000")
        q = self.queue
        if isinstance(q, bool) or not isinstance(q, int) or not 1 <= q <= 100:
            raise ConfigError(f"sensor {self.name}: queue {q!r}: use 1..100 scans")
        sp = self.status_poll_s
        if not (math.isfinite(sp) and (sp == 0 or 0.1 <= sp <= 3600)):
            raise ConfigError(f"sensor {self.name}: status_poll {sp!r}: use 0 (off) or 0.1..3600 s")
        pw = self.prewarm_ms
        if not (math.isfinite(pw) and 0 <= pw <= 10):
            raise ConfigError(f"sensor {self.name}: prewarm_ms {pw!r}: use 0 (off) to 10 ms")
        if self.handoff not in HANDOFFS:
            raise ConfigError(
                f"sensor {self.name}: handoff {self.handoff!r}: use {' or '.join(HANDOFFS)}"
            )
        if self.ros2 is not None:
            from service.ros2 import Ros2Config

            Ros2Config.from_mapping(self.ros2)  # validated now, built by serve
        if self.foxglove is not None:
            _keys(self.foxglove, _FOXGLOVE_KEYS, f"sensor {self.name}: foxglove")
            port = self.foxglove.get("port", FOXGLOVE_DEFAULT_PORT)
            if isinstance(port, bool) or not isinstance(port, int) or not 0 <= port <= 65535:
                raise ConfigError(f"sensor {self.name}: foxglove port {port!r}: use 0..65535")
        if not self.prefix:
            object.__setattr__(self, "prefix", schema.prefix_for(self.name))
        schema.validate_prefix(self.prefix)
        if self.dialect not in DIALECTS:
            raise ConfigError(f"sensor {self.name}: dialect {self.dialect!r}: use auto, a or b")
        _choice(self.name, "frequency", self.frequency_hz, FREQUENCIES_HZ, "Hz", optional=True)
        _choice(self.name, "resolution", self.resolution_deg, RESOLUTIONS_DEG, "deg", optional=True)
        _choice(self.name, "step", self.step_deg, STEPS_DEG, "deg")
        if self.resolution_deg is not None and self.step_deg < self.resolution_deg - 1e-9:
            raise ConfigError(
                f"sensor {self.name}: step {self.step_deg} deg is finer than the resolution "
                f"{self.resolution_deg} deg"
            )

    def public(self) -> dict[str, Any]:
        """The settings as served on ``<prefix>/config`` and in the status (no password)."""
        return {
            "name": self.name,
            "prefix": self.prefix,
            "url": redact_url(self.url or ""),
            "dialect": self.dialect,
            "frequency_hz": self.frequency_hz,
            "resolution_deg": self.resolution_deg,
            "step_deg": self.step_deg,
            "method": self.method,
            "publish_scans": self.publish_scans,
            "watchdog_periods": self.watchdog_periods,
            "queue": self.queue,
            "handoff": self.handoff,
            "status_poll_s": self.status_poll_s,
            "prewarm_ms": self.prewarm_ms,
            "ros2": None if self.ros2 is None else dict(self.ros2),
            "foxglove": None if self.foxglove is None else dict(self.foxglove),
        }


@dataclass(frozen=True)
class ServeSettings:
    sensors: tuple[SensorSettings, ...]
    zenoh: ZenohSettings = field(default_factory=ZenohSettings)
    allow_config_writes: bool = False
    log_format: str = "text"
    #: the CPU latency limit (µs) held while serving (:mod:`service.cpu_latency`); None: none
    cpu_latency_us: int | None = None

    def __post_init__(self) -> None:
        if not self.sensors:
            raise ConfigError(
                "no sensor: give --sensor URL (e.g. tcp://192.168.0.1:2111) "
                "or [[sensor]] tables in --config"
            )
        for s in self.sensors:
            if not s.url:
                raise ConfigError(f"sensor {s.name}: no url (give --sensor URL or url = ...)")
        for what in ("name", "prefix"):
            values = [getattr(s, what) for s in self.sensors]
            for i, value in enumerate(values):
                if value in values[:i]:
                    raise ConfigError(f"two sensors have the {what} {value!r}")
        if self.log_format not in LOG_FORMATS:
            raise ConfigError(f"log format {self.log_format!r}: use text or json")
        if self.cpu_latency_us is not None:
            CpuLatencyRequest(self.cpu_latency_us)  # checks the value; serve opens it


def add_frequency_argument(parser: Any, *, default: float | None, help: str) -> None:
    """``--frequency {25,50}``: the scan frequency (Hz), one of :data:`FREQUENCIES_HZ`."""
    _add_choice_argument(parser, "--frequency", FREQUENCIES_HZ, default, help)


def add_resolution_argument(parser: Any, *, default: float | None, help: str) -> None:
    """``--resolution {0.25,0.5}``: the angular resolution (deg), one of :data:`RESOLUTIONS_DEG`."""
    _add_choice_argument(parser, "--resolution", RESOLUTIONS_DEG, default, help)


def add_duration_argument(
    parser: Any,
    *,
    default: float | None = None,
    help: str = "stop after S seconds (default: run until Ctrl-C)",
) -> None:
    """``--duration S``: how long a command runs (s; default: until it is stopped)."""
    parser.add_argument("--duration", type=float, default=default, metavar="S", help=help)


def add_format_argument(parser: Any, *, help: str | None = None) -> None:
    """``--format {text,jsonl}``: lines for people (the default) or one JSON object a line."""
    parser.add_argument("--format", choices=("text", "jsonl"), default="text", help=help)


def _add_choice_argument(
    parser: Any, flag: str, choices: tuple[float, ...], default: float | None, help: str
) -> None:
    metavar = "{" + ",".join(f"{c:g}" for c in choices) + "}"
    parser.add_argument(
        flag, type=float, choices=choices, default=default, metavar=metavar, help=help
    )


def redact_url(url: str) -> str:
    """``url`` without a password (``tcp://user:secret@host`` -> ``tcp://user:***@host``)."""
    scheme, sep, rest = url.partition("://")
    if not sep or "@" not in rest.split("/", 1)[0]:
        return url
    cred, _, host = rest.partition("@")
    user = cred.split(":", 1)[0]
    return f"{scheme}://{user}:***@{host}" if ":" in cred else url


def _choice(
    sensor: str,
    what: str,
    value: float | None,
    choices: tuple[float, ...],
    unit: str,
    *,
    optional: bool = False,
) -> None:
    if value is None and optional:
        return
    ok = isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)
    if not ok or not any(abs(float(value) - c) < 1e-9 for c in choices):
        listed = ", ".join(f"{c:g}" for c in choices)
        raise ConfigError(f"sensor {sensor}: {what} {value!r} {unit}: use one of {listed}")


def _keys(table: Mapping[str, Any], allowed: set[str], where: str) -> None:
    unknown = sorted(set(table) - allowed)
    if unknown:
        raise ConfigError(f"{where}: unknown key(s) {', '.join(unknown)}; known: {sorted(allowed)}")


def _typed(table: Mapping[str, Any], key: str, kinds: type | tuple[type, ...], where: str) -> Any:
    value = table[key]
    allowed = kinds if isinstance(kinds, tuple) else (kinds,)
    if (isinstance(value, bool) and bool not in allowed) or not isinstance(value, kinds):
        raise ConfigError(f"{where}: {key} = {value!r} has the wrong type")
    return value


def load_file(path: str) -> dict[str, Any]:
    """The TOML document of ``--config``; :class:`ConfigError` when unreadable or invalid."""
    try:
        with open(path, "rb") as f:
            doc = tomllib.load(f)
    except FileNotFoundError:
        raise ConfigError(f"config {path}: no such file") from None
    except OSError as exc:
        raise ConfigError(f"config {path}: {exc.strerror or exc}") from exc
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"config {path}: invalid TOML: {exc}") from exc
    _keys(doc, _TOP_KEYS, f"config {path}")
    return doc


def zenoh_from_table(
    table: Mapping[str, Any], where: str, base_dir: str | None = None
) -> ZenohSettings:
    """``[zenoh]`` of the file; a relative ``config`` path is relative to ``base_dir`` (the TOML
    file's directory: a daemon's working directory is usually ``/``)."""
    _keys(table, _ZENOH_KEYS, where)
    kw: dict[str, Any] = {}
    if "config" in table:
        path = os.path.expanduser(_typed(table, "config", str, where))
        if base_dir is not None and not os.path.isabs(path):
            path = os.path.join(base_dir, path)
        kw["file"] = path
    if "mode" in table:
        mode = _typed(table, "mode", str, where)
        if mode not in MODES:
            raise ConfigError(f"{where}: mode {mode!r}: use one of {', '.join(MODES)}")
        kw["mode"] = mode
    for key in ("listen", "connect"):
        if key in table:
            value = [table[key]] if isinstance(table[key], str) else table[key]
            if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
                raise ConfigError(f"{where}: {key} must be a list of endpoint strings")
            kw[key] = tuple(value)
    if "multicast" in table:
        kw["multicast"] = _typed(table, "multicast", bool, where)
    if "lease_ms" in table:
        lease = _typed(table, "lease_ms", int, where)
        if lease < 100:
            raise ConfigError(f"{where}: lease_ms must be >= 100")
        kw["extra"] = {"transport/link/tx/lease": lease}
    return ZenohSettings(**kw)


def sensor_from_table(table: Mapping[str, Any], where: str) -> SensorSettings:
    if not isinstance(table, Mapping):
        raise ConfigError(f"{where}: a [[sensor]] entry must be a table")
    _keys(table, _SENSOR_KEYS, where)
    kw: dict[str, Any] = {}
    for key, (attr, kinds) in _SENSOR_FIELDS.items():
        if key in table:
            value = _typed(table, key, kinds, where)
            kw[attr] = float(value) if kinds is _NUMBER else value
    if "dialect" in kw:
        kw["dialect"] = kw["dialect"].lower()
    for key in ("ros2", "foxglove"):
        if key in table:
            kw[key] = dict(_typed(table, key, dict, where))
    return SensorSettings(**kw)


def resolve(args: Any) -> ServeSettings:
    """The settings of ``serve``: flags and variables (in ``args``) over the file over defaults."""
    path = getattr(args, "config", None)
    doc: dict[str, Any] = load_file(path) if path else {}
    where = f"config {path}" if path else "config"
    raw_sensors = doc.get("sensor", [])
    if isinstance(raw_sensors, Mapping):  # a single [sensor] table
        raw_sensors = [raw_sensors]
    if not isinstance(raw_sensors, list):
        raise ConfigError(f"{where}: sensor must be [[sensor]] tables")
    sensors = [sensor_from_table(t, f"{where}: sensor {i + 1}") for i, t in enumerate(raw_sensors)]

    url, name = getattr(args, "sensor", None), getattr(args, "name", None)
    if url is not None or name is not None:
        if len(sensors) > 1:
            raise ConfigError(
                f"{where} has {len(sensors)} sensors: --sensor/--name would be ambiguous; "
                "set url/name in the file"
            )
        base = sensors[0] if sensors else SensorSettings()
        changes: dict[str, Any] = {}
        if url is not None:
            changes["url"] = url
        if name is not None:
            changes["name"] = name
            if not sensors or raw_sensors[0].get("prefix") is None:
                changes["prefix"] = ""  # derive the prefix from the new name
        sensors = [replace(base, **changes)]
    for key in ("ros2", "foxglove"):  # top-level tables: the one sensor's
        if key in doc:
            if not isinstance(doc[key], Mapping):
                raise ConfigError(f"{where}: [{key}] must be a table")
            if len(sensors) != 1:
                raise ConfigError(
                    f"{where}: a top-level [{key}] needs exactly one sensor; with several, "
                    f"give each [[sensor]] its own [sensor.{key}] table"
                )
            if getattr(sensors[0], key) is not None:
                raise ConfigError(f"{where}: both [{key}] and [sensor.{key}]: keep one")
            sensors = [replace(sensors[0], **{key: dict(doc[key])})]
    ros2_flag, fox_flag = getattr(args, "ros2", None), getattr(args, "foxglove", None)
    if (ros2_flag or fox_flag is not None) and len(sensors) > 1:
        raise ConfigError(
            "--ros2/--foxglove address one sensor; with several, use [sensor.ros2] / "
            "[sensor.foxglove] tables in the file"
        )
    if ros2_flag and sensors and sensors[0].ros2 is None:
        sensors = [replace(sensors[0], ros2={})]
    if fox_flag is not None:
        if not sensors:
            sensors = [SensorSettings()]
        table = {**(sensors[0].foxglove or {}), "port": int(fox_flag)}
        sensors = [replace(sensors[0], foxglove=table)]
    # the device flags apply to every sensor (each named as its [[sensor]] key)
    overrides = {
        _SENSOR_FIELDS[key][0]: v
        for key in _DEVICE_FLAGS
        if (v := getattr(args, key, None)) is not None
    }
    if "dialect" in overrides:
        overrides["dialect"] = str(overrides["dialect"]).lower()
    sensors = [replace(s, **overrides) for s in sensors]

    zenoh_table = doc.get("zenoh", {})
    if not isinstance(zenoh_table, Mapping):
        raise ConfigError(f"{where}: zenoh must be a table")
    base_dir = os.path.dirname(os.path.abspath(path)) if path else None
    zenoh = settings_from_args(args, zenoh_from_table(zenoh_table, f"{where}: [zenoh]", base_dir))

    allow = getattr(args, "allow_config_writes", None)
    if allow is None:
        allow = doc.get("allow_config_writes", False)
        if not isinstance(allow, bool):
            raise ConfigError(f"{where}: allow_config_writes must be true or false")
    log_format = getattr(args, "log_format", None)
    if log_format is None:
        log_format = doc.get("log_format", "text")
    cpu_latency = getattr(args, "cpu_latency_us", None)
    if cpu_latency is None and "cpu_latency_us" in doc:
        cpu_latency = _typed(doc, "cpu_latency_us", int, where)
    return ServeSettings(
        sensors=tuple(sensors),
        zenoh=zenoh,
        allow_config_writes=bool(allow),
        log_format=str(log_format),
        cpu_latency_us=cpu_latency,
    )
