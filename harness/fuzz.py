"""Codec fuzzing: mutated real captures and random bytes through :class:`ColaConnection`.

``scanseg bench fuzz [--cases N] [--seed S] [--json]`` runs N seeded cases (default 100 000) and
prints cases/s, the issues found by type, the largest receive buffer and the peak traced memory.
Each case is a stretch of real frames from ``tests/data`` (or random bytes) damaged by one
mutator, followed by a trailer of good frames of the same dialect, fed in random chunk sizes:

``bitflip``, ``truncate``, ``insert``, ``delete``, ``splice`` (pieces of two frames),
``length`` (CoLa-B LEN corrupted), ``token`` (a CoLa-A token replaced, dropped, doubled),
``reframe`` (CoLa-B payload damaged, then framed with a correct XOR: the decoder sees it),
``header`` (stray ``02 02 02 02`` + LEN), ``garbage`` (bytes between frames), ``random``,
``overflow`` (more than a frame's worth without an end, so the buffer bound is hit).

The oracle (:func:`check_case`), shared with ``tests/harness/test_fuzz.py``:

- every event is a :class:`Telegram` or a :class:`ProtocolIssue` whose error is a
  :class:`~driver.errors.RemoteProtocolError`; anything raised is a finding (``crash``);
- bounded work: at most one event per input byte (+2), every case under ``CASE_TIMEOUT_S``
  (a ``SIGALRM`` guard turns a hang into a ``hang`` finding);
- bounded memory: after every ``receive_data`` the unparsed bytes are within ``max_buffer``
  (``overbuffer`` finding); every ``--trace-every``-th case runs again under tracemalloc;
- resync: every trailer frame is decoded byte for byte at its offset (``resync`` finding),
  except those lying inside a frame that began in the damage and claimed them (a corrupted LEN
  whose XOR happens to match, or whose declared end meets a header: ``swallowed``) and CoLa-A
  frames inside the LEN of a stray CoLa-B header (the codec looks only for CoLa-B headers there,
  cola-lms1xx.md 8.1: ``a_in_b_window``); both are counted, neither is a finding.
"""

from __future__ import annotations

import argparse
import json
import random
import signal
import struct
import sys
import threading
import time
import tracemalloc
from collections import Counter
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from driver.cola.framing import (
    MAX_FRAME,
    ColaConnection,
    ProtocolIssue,
    encode_telegram,
    frame_a,
    frame_b,
)
from driver.cola.telegram import Dialect, Role, Telegram
from driver.errors import CaptureError, DecodeError, RemoteProtocolError

#: default corpus: the real captures of the test suite
DATA_DIR = Path(__file__).resolve().parents[1] / "tests" / "data"
#: the smallest receive buffer ColaConnection allows: the bound is hit often
MAX_BUFFER = MAX_FRAME + 16
#: a case that takes longer than this is a hang (s)
CASE_TIMEOUT_S = 5.0

MUTATORS = (
    "bitflip",
    "truncate",
    "insert",
    "delete",
    "splice",
    "length",
    "token",
    "reframe",
    "header",
    "garbage",
    "random",
    "overflow",
)
#: relative frequency of each mutator (overflow cases are large, so rare)
_WEIGHTS = (10, 8, 8, 6, 8, 8, 8, 10, 4, 4, 4, 0.3)
_INTERESTING = b"\x02\x03\x20\x2b\x2d0123456789ABCDEFsSNRAWMFsFA\x00\x7f\xff"
_TOKENS = (
    b"",
    b"+",
    b"-",
    b"+-1",
    b"FFFFFFFFFFFFFFFF",
    b"99999999999999999999",
    b"-2147483649",
    b"ZZ",
    b"0x1",
    b"1.5e400",
    b"nan",
    b"+1.0",
    b"\x7f",
    b"0 0 0 0 0",
    b" ",
)


class CaseTimeout(Exception):
    """Raised by the SIGALRM guard: a case ran longer than ``CASE_TIMEOUT_S``."""


@dataclass(frozen=True)
class Corpus:
    """Real frames grouped in streams (one per capture direction), each tagged with its dialect."""

    streams: tuple[tuple[tuple[bytes, Dialect], ...], ...]
    by_dialect: dict[Dialect, tuple[bytes, ...]]

    @property
    def frames(self) -> int:
        return sum(len(s) for s in self.streams)


def load_corpus(data_dir: Path = DATA_DIR, per_file: int = 400) -> Corpus:
    """The first ``per_file`` telegrams of every capture in ``data_dir`` (via read_capture)."""
    from driver.captures import read_capture

    streams: dict[tuple[str, int, str], list[tuple[bytes, Dialect]]] = {}
    for path in sorted(data_dir.iterdir()) if data_dir.is_dir() else ():
        try:
            n = 0
            for item in read_capture(path):
                if item.is_issue or item.dialect is None:
                    continue
                streams.setdefault((path.name, item.stream, item.direction), []).append(
                    (item.raw, item.dialect)
                )
                n += 1
                if n >= per_file:
                    break
        except CaptureError:
            continue
    if not streams:
        raise CaptureError(f"no CoLa frames found in {data_dir}")
    # the CoLa-A captures hold few scans: add every captured CoLa-B scan re-encoded in CoLa-A
    for key, frames in list(streams.items()):
        again = []
        for raw, d in frames:
            if d is Dialect.B and b"LMDscandata" in raw[:30]:
                conn = ColaConnection(Role.MONITOR)
                conn.receive_data(raw)
                ev = conn.next_event()
                if isinstance(ev, Telegram):
                    again.append((encode_telegram(ev, Dialect.A), Dialect.A))
        if again:
            streams[(*key[:2], key[2] + " as CoLa-A")] = again
    by: dict[Dialect, list[bytes]] = {Dialect.A: [], Dialect.B: []}
    for s in streams.values():
        for raw, d in s:
            by[d].append(raw)
    return Corpus(
        streams=tuple(tuple(s) for s in streams.values()),
        by_dialect={d: tuple(v) for d, v in by.items() if v},
    )


@dataclass(frozen=True)
class Case:
    """One fuzz input: ``damage`` bytes then good ``trailer`` frames, fed as ``chunks`` sizes."""

    mutator: str
    damage: bytes
    trailer: tuple[bytes, ...]
    chunks: tuple[int, ...]

    @property
    def stream(self) -> bytes:
        return self.damage + b"".join(self.trailer)


# --- mutators -----------------------------------------------------------------------------------


def _rand_bytes(rng: random.Random, n: int) -> bytes:
    if rng.random() < 0.5:
        return bytes(rng.choice(_INTERESTING) for _ in range(n))
    return rng.randbytes(n)


def _b_frames(data: bytes) -> list[int]:
    """Offsets of CoLa-B headers at frame starts (walking by LEN)."""
    out, i = [], 0
    while data.startswith(b"\x02\x02\x02\x02", i) and i + 8 <= len(data):
        out.append(i)
        (n,) = struct.unpack_from(">I", data, i + 4)
        i += 9 + n
    return out


def mutate(rng: random.Random, name: str, victim: Sequence[bytes], other: bytes) -> bytes:
    """``victim`` frames damaged by mutator ``name`` (``other``: a frame to splice with)."""
    v = bytearray(b"".join(victim))
    if name == "bitflip":
        for _ in range(rng.randint(1, 8)):
            k = rng.randrange(len(v))
            v[k] ^= 1 << rng.randrange(8)
    elif name == "truncate":
        del v[rng.randrange(len(v)) :]
    elif name == "insert":
        k = rng.randrange(len(v) + 1)
        v[k:k] = _rand_bytes(rng, rng.randint(1, 64))
    elif name == "delete":
        a = rng.randrange(len(v))
        del v[a : a + rng.randint(1, max(1, len(v) // 4))]
    elif name == "splice":
        a, b = rng.randrange(len(v) + 1), rng.randrange(len(other) + 1)
        v = v[:a] + other[b:]
    elif name == "length":
        starts = _b_frames(bytes(v))
        if not starts:  # a CoLa-A frame: give it a CoLa-B header with a wild LEN instead
            v[0:0] = b"\x02\x02\x02\x02" + struct.pack(">I", rng.randrange(1, 2 * len(v) + 2))
        else:
            i = rng.choice(starts)
            (n,) = struct.unpack_from(">I", v, i + 4)
            new = rng.choice(
                (0, 1, n - 1, n + 1, n + rng.randint(2, 5000), max(0, n - rng.randint(2, n or 2)),
                 MAX_FRAME, MAX_FRAME + 1, 0xFFFFFFFF, rng.getrandbits(32))
            )  # fmt: skip
            struct.pack_into(">I", v, i + 4, max(0, min(new, 0xFFFFFFFF)))
    elif name == "token":
        frames = [bytearray(f) for f in victim]
        f = rng.choice(frames)
        if f[:1] == b"\x02" and f[1:2] != b"\x02" and f.endswith(b"\x03"):
            toks = bytes(f[1:-1]).split(b" ")
            k = rng.randrange(len(toks))
            op = rng.randrange(4)
            if op == 0:
                toks[k] = rng.choice(_TOKENS)
            elif op == 1:
                del toks[k]
            elif op == 2:
                toks.insert(k, toks[k])
            else:
                toks[k] = toks[k][: rng.randrange(len(toks[k]) + 1)]
            payload = b" ".join(toks)
            f[:] = b"\x02" + payload + b"\x03"
        else:  # CoLa-B: corrupt the command name, then frame it properly
            p = bytearray(f[8:-1])
            end = p.find(b" ", 4)
            if end > 4:
                p[4:end] = rng.choice((b"LMDscandatX", b"", b"A" * 40, b"LMDscandata"))
            if p:
                f[:] = frame_b(bytes(p[:MAX_FRAME]))
        v = bytearray(b"".join(frames))
    elif name == "reframe":
        f = rng.choice(victim)
        if f.startswith(b"\x02\x02\x02\x02"):
            p = bytearray(f[8:-1])
            op = rng.randrange(3)
            if op == 0 and p:
                for _ in range(rng.randint(1, 4)):
                    k = rng.randrange(len(p))
                    p[k] ^= 1 << rng.randrange(8)
            elif op == 1 and len(p) > 1:
                del p[rng.randrange(1, len(p)) :]
            else:
                k = rng.randrange(len(p) + 1)
                p[k:k] = _rand_bytes(rng, rng.randint(1, 16))
            v = bytearray(frame_b(bytes(p[:MAX_FRAME]) or b"s"))
        else:  # CoLa-A: printable damage keeps the framing; the decoder sees it
            p = bytearray(f[1:-1])
            for _ in range(rng.randint(1, 4)):
                if p:
                    p[rng.randrange(len(p))] = rng.randrange(0x20, 0x7F)
            v = bytearray(frame_a(bytes(p)))
    elif name == "header":
        k = rng.randrange(len(v) + 1)
        n = rng.choice((0, 1, 16, len(v), MAX_FRAME, rng.getrandbits(32)))
        v[k:k] = b"\x02\x02\x02\x02" + struct.pack(">I", n)
    elif name == "garbage":
        pieces = [bytearray(f) for f in victim]
        out = bytearray()
        for p in pieces:
            out += bytes(b for b in _rand_bytes(rng, rng.randint(0, 40)) if b != 0x02) + p
        v = out
    elif name == "random":
        v = bytearray(_rand_bytes(rng, rng.randint(0, 3000)))
    elif name == "overflow":
        size = rng.randint(MAX_FRAME + 10, MAX_BUFFER + MAX_FRAME)
        if rng.random() < 0.5:
            v = bytearray(b"\x02" + b"A" * size)  # a CoLa-A telegram that never ends
        else:  # a CoLa-B frame that claims more than it brings
            v = bytearray(
                b"\x02\x02\x02\x02" + struct.pack(">I", MAX_FRAME) + b"sSN " * (size // 4)
            )
    else:
        raise ValueError(f"unknown mutator {name!r}")
    return bytes(v)


def _chunks(rng: random.Random, total: int) -> tuple[int, ...]:
    out, left = [], total
    mode = rng.randrange(4)
    if mode == 1 and total > 4000:  # byte-wise feeds of big scans cost much, find little more
        mode = 2
    while left > 0:
        if mode == 0:
            n = left
        elif mode == 1:
            n = rng.randint(1, 8)
        elif mode == 2:
            n = rng.randint(1, 1500)
        else:
            n = rng.choice((1, 7, 64, 1448, 4096, 65536))
        n = min(n, left)
        out.append(n)
        left -= n
        if len(out) > 20000:  # a byte-wise feed of a large case: finish in one piece
            out.append(left)
            break
    return tuple(x for x in out if x > 0)


def make_case(rng: random.Random, corpus: Corpus, mutator: str | None = None) -> Case:
    """A seeded random case (mutator drawn by weight unless given)."""
    name = mutator or rng.choices(MUTATORS, _WEIGHTS)[0]
    stream = rng.choice(corpus.streams)
    k = rng.randint(1, 3)
    i = rng.randrange(len(stream))
    victim = [f for f, _ in stream[i : i + k]]
    dialect = stream[i][1]
    pool = corpus.by_dialect[dialect]
    trailer = tuple(rng.choice(pool) for _ in range(rng.randint(1, 3)))
    other_pool = rng.choice(list(corpus.by_dialect.values()))
    damage = mutate(rng, name, victim, rng.choice(other_pool))
    return Case(name, damage, trailer, _chunks(rng, len(damage) + sum(map(len, trailer))))


# --- the oracle ---------------------------------------------------------------------------------


@dataclass
class Outcome:
    """What one case did: events by type, findings (empty = the codec behaved)."""

    telegrams: int = 0
    issues: Counter[str] = field(default_factory=Counter)
    findings: list[str] = field(default_factory=list)
    swallowed: int = 0
    a_in_b_window: int = 0
    max_buffered: int = 0
    seconds: float = 0.0


def check_case(case: Case, role: Role = Role.MONITOR, max_buffer: int = MAX_BUFFER) -> Outcome:
    """Feed ``case`` and judge it (see the module docstring); never raises for codec faults."""
    out = Outcome()
    data = case.stream
    conn = ColaConnection(role, max_buffer=max_buffer, keep_frames=True)
    damage_end = len(case.damage)
    expected: dict[int, bytes] = {}
    pos = damage_end
    for f in case.trailer:
        expected[pos] = f
        pos += len(f)
    got: dict[int, bytes] = {}
    claims: list[tuple[int, int]] = []  # spans of frames that began in the damage (XOR checked)
    events = 0
    t0 = time.perf_counter()

    def take() -> None:
        nonlocal events
        for ev in conn.events():
            events += 1
            off = conn.last_offset
            if isinstance(ev, Telegram):
                out.telegrams += 1
                got[off] = conn.last_frame
                if off < damage_end:
                    claims.append((off, off + len(conn.last_frame)))
            elif isinstance(ev, ProtocolIssue):
                if not isinstance(ev.error, RemoteProtocolError):
                    out.findings.append(f"untyped issue error {type(ev.error).__name__}")
                out.issues[type(ev.error).__name__] += 1
                # a frame whose XOR matched (DecodeError) or that ended where a header follows
                # (checksum mismatch over the whole claim) took its bytes as one frame
                framed = isinstance(ev.error, DecodeError) or "checksum" in str(ev.error)
                if off < damage_end and framed:
                    claims.append((ev.offset, ev.offset + ev.length))
            else:
                out.findings.append(f"unexpected event {type(ev).__name__}")
                continue
            if events > len(data) + 2:
                raise OverflowError("more events than input bytes")

    try:
        p = 0
        for n in case.chunks:
            conn.receive_data(data[p : p + n])
            p += n
            out.max_buffered = max(out.max_buffered, conn.buffered)
            if conn.buffered > max_buffer:
                out.findings.append(f"overbuffer: {conn.buffered} > {max_buffer}")
            take()
        conn.receive_data(b"")
        take()
    except CaseTimeout:
        out.findings.append("hang")
    except Exception as exc:  # the finding we hunt: anything escaping the codec
        out.findings.append(f"crash {type(exc).__name__}: {exc}")
    out.seconds = time.perf_counter() - t0
    if out.findings:
        return out
    b_windows = _b_windows(data, damage_end)
    for off, frame in expected.items():
        if got.get(off) == frame:
            continue
        end = off + len(frame)
        if any(a < end and off < b for a, b in claims):
            out.swallowed += 1
        elif not frame.startswith(b"\x02\x02") and any(a < end and off < b for a, b in b_windows):
            out.a_in_b_window += 1
        else:
            out.findings.append(f"resync: trailer frame at {off} not decoded")
    return out


def _b_windows(data: bytes, damage_end: int) -> list[tuple[int, int]]:
    """Spans claimed by CoLa-B headers that start in the damage: inside them the codec looks only
    for CoLa-B headers (cola-lms1xx.md 8.1), so a CoLa-A frame there is not looked for."""
    out = []
    j = data.find(b"\x02\x02\x02\x02")
    while 0 <= j < damage_end:
        if j + 8 <= len(data):
            (n,) = struct.unpack_from(">I", data, j + 4)
            if 0 < n <= MAX_FRAME:
                out.append((j, j + 9 + n))
        j = data.find(b"\x02\x02\x02\x02", j + 1)
    return out


class HangGuard:
    """``with HangGuard(s):`` raises :class:`CaseTimeout` in the block after ``s`` seconds (SIGALRM;
    main thread on POSIX only, else a no-op). A timer already set (pytest-timeout's) is kept:
    its handler and remaining time are restored, and it still fires if it was due first."""

    def __init__(self, seconds: float) -> None:
        self.seconds = seconds
        self.armed = hasattr(signal, "setitimer") and (
            threading.current_thread() is threading.main_thread()
        )

    def __enter__(self) -> HangGuard:
        if not self.armed:
            return self
        self._prev = signal.getsignal(signal.SIGALRM)
        self._left, self._interval = signal.getitimer(signal.ITIMER_REAL)
        self._t0 = time.monotonic()
        signal.signal(signal.SIGALRM, self._fire)
        limit = self.seconds if self._left <= 0 else min(self.seconds, self._left)
        signal.setitimer(signal.ITIMER_REAL, limit)
        return self

    def _fire(self, sig: int, frame: Any) -> None:
        if time.monotonic() - self._t0 >= self.seconds - 1e-3 or not callable(self._prev):
            raise CaseTimeout
        self._left = 0.0  # the outer timer was due first: hand it over
        self._prev(sig, frame)

    def __exit__(self, *exc: object) -> None:
        if not self.armed:
            return
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, self._prev)
        if self._left > 0:
            left = max(1e-3, self._left - (time.monotonic() - self._t0))
            signal.setitimer(signal.ITIMER_REAL, left, self._interval)


@dataclass
class FuzzReport:
    """Totals of a run (see :func:`fuzz`)."""

    cases: int = 0
    seconds: float = 0.0
    bytes_in: int = 0
    telegrams: int = 0
    issues: Counter[str] = field(default_factory=Counter)
    by_mutator: Counter[str] = field(default_factory=Counter)
    findings: list[tuple[int, str, str]] = field(default_factory=list)  # (case, mutator, what)
    swallowed: int = 0
    a_in_b_window: int = 0
    max_buffered: int = 0
    max_case_s: float = 0.0
    peak_traced_bytes: int = 0
    traced_cases: int = 0

    def as_dict(self) -> dict[str, Any]:
        return {
            "kind": "fuzz",
            "cases": self.cases,
            "seconds": self.seconds,
            "cases_per_s": self.cases / self.seconds if self.seconds else 0.0,
            "mb_in": self.bytes_in / 1e6,
            "telegrams": self.telegrams,
            "issues": dict(self.issues.most_common()),
            "by_mutator": dict(sorted(self.by_mutator.items())),
            "findings": len(self.findings),
            "first_findings": [list(f) for f in self.findings[:20]],
            "swallowed_trailer_frames": self.swallowed,
            "cola_a_trailer_frames_in_b_window": self.a_in_b_window,
            "max_buffered": self.max_buffered,
            "max_buffer": MAX_BUFFER,
            "max_case_ms": self.max_case_s * 1e3,
            "peak_traced_mb": self.peak_traced_bytes / 2**20,
            "traced_cases": self.traced_cases,
            "ok": not self.findings,
        }


def iter_cases(corpus: Corpus, n: int, seed: int) -> Iterator[tuple[int, Case]]:
    """``n`` cases; case ``i`` depends only on (seed, i), so any finding replays alone."""
    for i in range(n):
        yield i, make_case(random.Random(f"{seed}:{i}"), corpus)


def fuzz(
    cases: int,
    seed: int = 0,
    corpus: Corpus | None = None,
    trace_every: int = 50,
    progress: Any = None,
) -> FuzzReport:
    """Run ``cases`` seeded cases through :func:`check_case`; every ``trace_every``-th case is run
    again under tracemalloc for the peak memory (0: never)."""
    corpus = corpus or load_corpus()
    rep = FuzzReport()
    t0 = time.perf_counter()
    next_progress = t0 + 10.0
    for i, case in iter_cases(corpus, cases, seed):
        with HangGuard(CASE_TIMEOUT_S):
            o = check_case(case)
        rep.cases += 1
        rep.bytes_in += len(case.stream)
        rep.telegrams += o.telegrams
        rep.issues.update(o.issues)
        rep.by_mutator[case.mutator] += 1
        rep.swallowed += o.swallowed
        rep.a_in_b_window += o.a_in_b_window
        rep.max_buffered = max(rep.max_buffered, o.max_buffered)
        rep.max_case_s = max(rep.max_case_s, o.seconds)
        rep.findings.extend((i, case.mutator, f) for f in o.findings)
        if trace_every and (i % trace_every == 0 or case.mutator == "overflow"):
            tracemalloc.start()
            try:
                check_case(case)
                rep.peak_traced_bytes = max(
                    rep.peak_traced_bytes, tracemalloc.get_traced_memory()[1]
                )
            finally:
                tracemalloc.stop()
            rep.traced_cases += 1
        if progress is not None and time.perf_counter() >= next_progress:
            next_progress += 10.0
            el = time.perf_counter() - t0
            print(f"  {rep.cases:8d} cases  {rep.cases / el:7.0f}/s  findings {len(rep.findings)}",
                  file=progress, flush=True)  # fmt: skip
    rep.seconds = time.perf_counter() - t0
    return rep


# --- scanseg bench fuzz ---------------------------------------------------------------------------


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--cases", type=int, default=100_000, metavar="N", help="default 100000")
    parser.add_argument("--seed", type=int, default=0, metavar="S", help="default 0")
    parser.add_argument("--data", type=Path, default=DATA_DIR, metavar="DIR", help="captures")
    parser.add_argument(
        "--trace-every", type=int, default=50, metavar="K", help="tracemalloc every K-th case"
    )
    parser.add_argument("--json", action="store_true", help="one JSON object")


def run(args: argparse.Namespace) -> int:
    from scanseg.errors import ConfigError

    if args.cases <= 0:
        raise ConfigError("--cases must be positive")
    corpus = load_corpus(args.data)
    if not args.json:
        print(
            f"scanseg bench fuzz: {args.cases} cases, seed {args.seed}, corpus {corpus.frames} "
            f"frames in {len(corpus.streams)} streams",
            flush=True,
        )
    rep = fuzz(args.cases, args.seed, corpus, args.trace_every, None if args.json else sys.stdout)
    r = rep.as_dict()
    if args.json:
        print(json.dumps(r))
        return 0 if rep.cases and not rep.findings else 1
    print(f"  {r['cases']} cases in {r['seconds']:.1f} s: {r['cases_per_s']:.0f} cases/s, "
          f"{r['mb_in']:.1f} MB in, {r['telegrams']} telegrams decoded")  # fmt: skip
    print("  issues by type: " + ", ".join(f"{k} {v}" for k, v in r["issues"].items()))
    print("  cases by mutator: " + ", ".join(f"{k} {v}" for k, v in r["by_mutator"].items()))
    print(f"  max buffered {r['max_buffered']} B (bound {MAX_BUFFER}); slowest case "
          f"{r['max_case_ms']:.1f} ms; peak traced memory {r['peak_traced_mb']:.2f} MB "
          f"over {r['traced_cases']} cases")  # fmt: skip
    print(f"  trailer frames inside a frame that began in the damage (its LEN claimed them, its XOR"
          f" matched or a header followed its end): {r['swallowed_trailer_frames']}; CoLa-A trailer"
          f" frames inside a stray CoLa-B header's LEN (only CoLa-B is looked for there): "
          f"{r['cola_a_trailer_frames_in_b_window']}")  # fmt: skip
    print(f"  findings: {r['findings']}")
    for i, mut, what in rep.findings[:20]:
        print(f"    case {i} ({mut}, replay: --seed {args.seed} case {i}): {what}")
    return 0 if not rep.findings else 1
