"""Fault injection for the fake sensor: ``--fault SPEC`` (repeatable).

Grammar::

    SPEC   := KIND [":" PARAM ("," PARAM)*]
    PARAM  := KEY "=" VALUE  |  FLAG

Scan-counted triggers (``after``, ``every``, ``count``) are shared by every kind that fires on
scans. ``n`` is the 1-based number of the scan telegram: counted per connection for the transport
faults, per device (since power-up) for ``restart`` and ``dialect``. A fault fires at scan
``n = after + 1`` and, when ``every=M`` is given, again at ``after + 1 + M``, ``after + 1 + 2M``...
``count=K`` caps how often it fires over the device's whole life (default: no cap for the
transport faults, which fire again on every new connection; once for ``restart`` / ``dialect``).

=================================================  ==============================================
kind and parameters                                effect (what a client observes)
=================================================  ==============================================
``disconnect:after=N[,every=M][,count=K][,rst]``   the connection is closed instead of sending scan
                                                   N+1 (FIN; ``rst`` resets it instead)
``stall:seconds=S[,after=N][,every=M][,count=K]``  from scan N+1 on, nothing is sent for S seconds:
                                                   scans due then are dropped, answers wait
``garbage:every=N[,bytes=K][,after=A][,count=C]``  K (default 16) seeded random bytes (never 0x02,
                                                   so they never start a frame) before every N-th
                                                   scan
``corrupt-checksum:every=N[,after=A][,count=C]``   every N-th scan is damaged: CoLa-B: its XOR byte
                                                   is inverted; CoLa-A (no checksum): one byte in
                                                   the middle becomes 0x7F, which breaks framing
``slow-write:bytes_per_s=R[,count=K]``             everything sent on a connection is paced to R
                                                   bytes/s in small chunks (scans that pile up are
                                                   dropped, see the writer queue bound)
``partial-writes[:max=K][,count=C]``               every telegram goes out in seeded pieces of
                                                   1..K bytes (default 7), one send() each, 1 ms
                                                   apart, so it arrives split
``refuse:seconds=S[,at=T]``                        the listening sockets are closed from T s
                                                   (default 0) after start for S s: connects fail
                                                   with ECONNREFUSED; the same ports come back
``sfa:command=NAME[,code=C][,after=N][,count=K]``  requests named NAME (``SetAccessMode``, or with
                                                   the type: ``sRN field029``) are answered sFA C;
                                                   the first N matches are answered normally.
                                                   Default C: 3 for sRN/sWN, 2 for sMN, 15 for sEN
``drop:command=NAME[,after=N][,count=K]``          requests named NAME get no answer at all
``restart:after=N[,down=S][,every=M][,count=K]``   after N device scans the device restarts: every
                                                   client is dropped, the ports refuse for S s
                                                   (default 0.5), counters and clocks reset, the
                                                   configuration falls back to what mEEwriteall
                                                   saved, and it boots (warm-up) again
``dialect:after=N,to=a|b``                         after N device scans EIHstCola becomes ``to``:
                                                   answers and scans switch dialect
``status:code=C[,after=N][,scans=K]``              from device scan N+1 on (for K scans; default
                                                   for good) the scans' device-status word has
                                                   the bits C: 1 error, 2 contamination warning,
                                                   4 contamination error (sent low byte first)
``late-first-scan:seconds=S[,after=N][,count=K]``  after ``sEN LMDscandata 1`` the stream begins
                                                   with the first scan that starts S s later
                                                   (instead of the next one); the first N
                                                   subscriptions are served normally. clearpath
                                                   gives up after 100 ms
=================================================  ==============================================

Faults are not special cases in the device model: the transport faults live in
:class:`ConnectionManipulator`, which turns each outgoing telegram into a list of write steps;
``sfa`` / ``drop`` / ``restart`` / ``dialect`` / ``status`` / ``late-first-scan`` are hooks the
device and server consult (:meth:`FaultPlan.answer_override`, :meth:`FaultPlan.device_actions`,
:meth:`FaultPlan.device_status`, :meth:`FaultPlan.first_scan_delay`, :meth:`FaultPlan.refusals`).
Every firing is counted in :class:`FaultPlan` (``plan.fired("garbage")``) so tests can see it.
"""

from __future__ import annotations

import random
import threading
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field, replace

from driver.errors import ConfigError

#: each kind and its keys, one kind a line: ``*`` marks a required key, ``?`` a flag (no value)
_KIND_KEYS = """
disconnect        after* every count rst?
stall             seconds* after every count
garbage           every* bytes after count
corrupt-checksum  every* after count
slow-write        bytes_per_s* count
partial-writes    max count
refuse            seconds* at
sfa               command* code after count
drop              command* after count
restart           after* down every count
dialect           after* to*
status            code* after scans
late-first-scan   seconds* after count
"""


def _kind_keys(keys: list[str]) -> tuple[frozenset[str], frozenset[str], frozenset[str]]:
    """(allowed keys, required keys, flags) of one line of :data:`_KIND_KEYS`."""
    allowed = frozenset(k.rstrip("*") for k in keys if not k.endswith("?"))
    required = frozenset(k[:-1] for k in keys if k.endswith("*"))
    return allowed, required, frozenset(k[:-1] for k in keys if k.endswith("?"))


#: kind -> (allowed keys, required keys, flags)
_KINDS = {kind: _kind_keys(keys) for kind, *keys in map(str.split, _KIND_KEYS.strip().splitlines())}
KINDS: tuple[str, ...] = tuple(_KINDS)
_FLOAT_KEYS = frozenset({"seconds", "at", "down", "bytes_per_s"})
_INT_KEYS = frozenset({"after", "every", "count", "bytes", "code", "max", "scans"})
_SCAN_TRANSPORT = frozenset({"disconnect", "stall", "garbage", "corrupt-checksum"})
_DEVICE_KINDS = frozenset({"restart", "dialect"})


@dataclass(frozen=True)
class FaultSpec:
    """One parsed ``--fault`` argument. ``text`` is the spec as given (for logs)."""

    kind: str
    text: str
    after: int = 0
    every: int | None = None
    count: int | None = None
    seconds: float = 0.0
    at: float = 0.0
    down: float = 0.5
    bytes: int = 16
    bytes_per_s: float = 0.0
    max: int = 7
    command: str = ""
    code: int | None = None
    to: str = ""
    rst: bool = False
    scans: int | None = None

    def fires_at(self, n: int) -> bool:
        """Whether a scan-counted fault fires at the ``n``-th (1-based) scan."""
        first = self.after + 1
        if n < first:
            return False
        return n == first if self.every is None else (n - first) % self.every == 0

    def matches(self, kind: str, name: str) -> bool:
        """Whether a request ``kind name`` is the one ``command=`` names."""
        cmd = self.command
        return cmd == name or cmd == f"{kind} {name}"


def parse_fault(text: str) -> FaultSpec:
    """Parse one SPEC (see the module docstring); bad specs raise :class:`ConfigError`."""
    raw = text.strip()
    kind, _, rest = raw.partition(":")
    kind = kind.strip().lower()
    if kind not in _KINDS:
        raise ConfigError(f"--fault {text!r}: unknown kind {kind!r}; kinds: {', '.join(KINDS)}")
    allowed, required, flags = _KINDS[kind]
    values: dict[str, object] = {}
    for item in filter(None, (p.strip() for p in rest.split(","))):
        key, eq, value = item.partition("=")
        key = key.strip().lower().replace("-", "_")
        if not eq:
            if key not in flags:
                raise ConfigError(f"--fault {text!r}: {item!r} is not KEY=VALUE")
            values[key] = True
            continue
        if key not in allowed:
            raise ConfigError(
                f"--fault {text!r}: {kind} takes {', '.join(sorted(allowed | flags))}, not {key!r}"
            )
        value = value.strip()
        try:
            if key in _INT_KEYS:
                values[key] = int(value, 0)
            elif key in _FLOAT_KEYS:
                values[key] = float(value)
            else:
                values[key] = value
        except ValueError as exc:
            raise ConfigError(f"--fault {text!r}: {key}={value!r} is not a number") from exc
    missing = required - values.keys()
    if missing:
        raise ConfigError(f"--fault {text!r}: {kind} needs {', '.join(sorted(missing))}")
    spec = FaultSpec(kind=kind, text=raw, **values)  # type: ignore[arg-type]
    _validate(spec, text)
    if kind in ("garbage", "corrupt-checksum") and "after" not in values and spec.every:
        spec = replace(spec, after=spec.every - 1)
    if kind in _DEVICE_KINDS and spec.count is None and spec.every is None:
        spec = replace(spec, count=1)
    return spec


def _validate(spec: FaultSpec, text: str) -> None:
    """The first rule ``spec`` breaks, as a ConfigError (parse_fault made every value's type)."""
    kind = spec.kind
    rules = (
        (spec.after < 0, "after must be >= 0"),
        (spec.every is not None and spec.every < 1, "every must be >= 1"),
        (spec.count is not None and spec.count < 1, "count must be >= 1"),
        (
            kind in ("stall", "refuse", "late-first-scan") and spec.seconds <= 0,
            "seconds must be > 0",
        ),
        (spec.at < 0 or spec.down < 0, "times must be >= 0"),
        (kind == "garbage" and not 1 <= spec.bytes <= 65536, "bytes must be 1..65536"),
        (kind == "slow-write" and spec.bytes_per_s <= 0, "bytes_per_s must be > 0"),
        (kind == "partial-writes" and spec.max < 1, "max must be >= 1"),
        (spec.code is not None and not 0 <= spec.code <= 0xFFFF, "code must be 0..65535"),
        (spec.scans is not None and spec.scans < 1, "scans must be >= 1"),
        (kind == "dialect" and spec.to.lower() not in ("a", "b"), "to must be a or b"),
        (kind in ("sfa", "drop") and not spec.command, "command must name a request"),
    )
    for broken, msg in rules:
        if broken:
            raise ConfigError(f"--fault {text!r}: {msg}")


def parse_faults(texts: Iterable[str]) -> tuple[FaultSpec, ...]:
    return tuple(parse_fault(t) for t in texts)


# --- run time ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class Send:
    """Write these bytes with one ``send()``."""

    data: bytes


@dataclass(frozen=True)
class Sleep:
    """Wait this long (s) before the next step."""

    seconds: float


@dataclass(frozen=True)
class Close:
    """Close the connection (``reset``: with an RST instead of a FIN)."""

    reset: bool = False


Step = Send | Sleep | Close


@dataclass
class _Counter:
    fired: int = 0
    matched: int = 0


class FaultPlan:
    """The faults of one fake sensor, with thread-safe counters of what fired.

    ``seed`` makes garbage bytes and split points reproducible.
    """

    def __init__(self, specs: Sequence[FaultSpec] = (), *, seed: int = 0) -> None:
        self.specs: tuple[FaultSpec, ...] = tuple(specs)
        self.seed = seed
        self._lock = threading.Lock()
        self._counters: dict[int, _Counter] = {i: _Counter() for i in range(len(self.specs))}
        self._connections = 0
        self._status = tuple((i, s) for i, s in enumerate(self.specs) if s.kind == "status")

    # -- counters
    def fired(self, kind: str) -> int:
        """How often faults of ``kind`` fired so far (all specs of that kind)."""
        with self._lock:
            return sum(self._counters[i].fired for i, s in enumerate(self.specs) if s.kind == kind)

    def snapshot(self) -> dict[str, int]:
        """``{spec text: times fired}`` for every spec."""
        with self._lock:
            return {s.text: self._counters[i].fired for i, s in enumerate(self.specs)}

    def _try_fire(self, index: int) -> bool:
        spec = self.specs[index]
        with self._lock:
            c = self._counters[index]
            if spec.count is not None and c.fired >= spec.count:
                return False
            c.fired += 1
            return True

    def _match_and_fire(self, index: int) -> bool:
        """Count a match of spec ``index``; it fires once ``after`` matches have passed (and
        its ``count`` allows)."""
        with self._lock:
            c = self._counters[index]
            c.matched += 1
            if c.matched <= self.specs[index].after:
                return False
        return self._try_fire(index)

    # -- server hooks
    def refusals(self) -> list[tuple[float, float]]:
        """``(start, seconds)`` windows, relative to server start, in which connects fail."""
        return [(s.at, s.seconds) for s in self.specs if s.kind == "refuse"]

    def note_refusal(self) -> None:
        for i, s in enumerate(self.specs):
            if s.kind == "refuse":
                self._try_fire(i)
                return

    def manipulator(self) -> ConnectionManipulator:
        """A fresh transport manipulator for a new connection."""
        with self._lock:
            self._connections += 1
            conn = self._connections
        return ConnectionManipulator(self, random.Random(self.seed * 1_000_003 + conn))

    # -- device hooks
    def answer_override(self, kind: str, name: str) -> tuple[str, int] | None:
        """For a request ``kind name``: ``("sfa", code)``, ``("drop", 0)`` or ``None``."""
        for i, s in enumerate(self.specs):
            if s.kind not in ("sfa", "drop") or not s.matches(kind, name):
                continue
            if not self._match_and_fire(i):
                continue
            if s.kind == "drop":
                return ("drop", 0)
            code = s.code if s.code is not None else {"sMN": 2, "sEN": 15}.get(kind, 3)
            return ("sfa", code)
        return None

    def first_scan_delay(self) -> float:
        """Seconds (0: none) by which the ``late-first-scan`` faults hold back the stream of a
        new ``sEN LMDscandata 1``; counts the subscription."""
        held = 0.0
        for i, s in enumerate(self.specs):
            if s.kind == "late-first-scan" and self._match_and_fire(i):
                held += s.seconds
        return held

    def device_status(self, n: int) -> int:
        """The status bits the ``status`` faults set in device scan ``n`` (1-based; 0: none).
        Each counts as fired once, at its first scan."""
        word = 0
        for i, s in self._status:
            if n > s.after and (s.scans is None or n <= s.after + s.scans):
                word |= s.code or 0
                if n == s.after + 1:
                    self._try_fire(i)
        return word

    def device_actions(self, n: int) -> list[FaultSpec]:
        """The device faults (restart, dialect) that fire at device scan ``n`` (1-based)."""
        out = []
        for i, s in enumerate(self.specs):
            if s.kind in _DEVICE_KINDS and s.fires_at(n) and self._try_fire(i):
                out.append(s)
        return out


@dataclass
class ConnectionManipulator:
    """Transport-side faults of one connection: outgoing telegram -> write steps."""

    plan: FaultPlan
    rng: random.Random
    scans: int = 0
    stall_until: float = 0.0
    _specs: tuple[tuple[int, FaultSpec], ...] = field(default=(), init=False)

    def __post_init__(self) -> None:
        self._specs = tuple(enumerate(self.plan.specs))

    def steps(self, data: bytes, *, is_scan: bool, binary: bool, now: float) -> list[Step]:
        """The steps that send one telegram ``data`` (CoLa-B if ``binary``) at time ``now``."""
        out: list[Step] = []
        if is_scan:
            self.scans += 1
            n = self.scans
            for i, s in self._specs:
                if s.kind not in _SCAN_TRANSPORT or not s.fires_at(n):
                    continue
                if not self.plan._try_fire(i):
                    continue
                if s.kind == "disconnect":
                    return [Close(reset=s.rst)]
                if s.kind == "stall":
                    self.stall_until = max(self.stall_until, now + s.seconds)
                elif s.kind == "garbage":
                    out.append(Send(self._garbage(s.bytes)))
                elif s.kind == "corrupt-checksum":
                    data = _corrupt(data, binary)
            if now < self.stall_until:
                return []
        elif now < self.stall_until:
            out.insert(0, Sleep(self.stall_until - now))
        out.extend(self._write_steps(data))
        return out

    def _garbage(self, n: int) -> bytes:
        return bytes(self.rng.choice(_GARBAGE_ALPHABET) for _ in range(n))

    def _write_steps(self, data: bytes) -> list[Step]:
        for i, s in self._specs:
            if s.kind == "slow-write" and self.plan._try_fire(i):
                chunk = max(1, int(s.bytes_per_s * 0.01))
                steps: list[Step] = []
                for off in range(0, len(data), chunk):
                    piece = data[off : off + chunk]
                    steps += [Send(piece), Sleep(len(piece) / s.bytes_per_s)]
                return steps
        for i, s in self._specs:
            if s.kind == "partial-writes" and self.plan._try_fire(i):
                steps = []
                off = 0
                while off < len(data):
                    size = self.rng.randint(1, s.max)
                    steps += [Send(data[off : off + size]), Sleep(0.001)]
                    off += size
                return steps[:-1]
        return [Send(data)]


_GARBAGE_ALPHABET = bytes(b for b in range(256) if b != 0x02)


def _corrupt(data: bytes, binary: bool) -> bytes:
    buf = bytearray(data)
    if binary:
        buf[-1] ^= 0xFF
    else:
        buf[len(buf) // 2] = 0x7F
    return bytes(buf)
