"""Codec fuzzing (issue 5): mutated real captures, hypothesis streams and telegrams, mutated
pcapng files. Only typed issues, bounded work and memory, and every good frame after the damage
is decoded (the oracle is harness.fuzz.check_case; ``scanseg bench fuzz`` is the long run)."""

from __future__ import annotations

import json
import random
import subprocess
import sys
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from driver.captures import read_capture
from driver.cola import ProtocolIssue, Telegram, frame_a, frame_b
from driver.errors import CaptureError, RemoteProtocolError
from harness.fuzz import (
    MAX_BUFFER,
    MUTATORS,
    Case,
    CaseTimeout,
    HangGuard,
    check_case,
    fuzz,
    load_corpus,
    make_case,
    mutate,
)

DATA = Path(__file__).resolve().parents[1] / "data"
CORPUS = load_corpus(DATA)
HYP = settings(
    max_examples=100,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.too_slow],
)


def frames_of(dialect_b: bool) -> tuple[bytes, ...]:
    return tuple(
        f for f in CORPUS.by_dialect.values() for f in f if f.startswith(b"\x02\x02") is dialect_b
    )


B_FRAMES = frames_of(True)
A_FRAMES = frames_of(False)


def assert_clean(case: Case) -> None:
    o = check_case(case)
    assert o.findings == [], (case.mutator, o.findings, case.damage[:64])
    assert o.max_buffered <= MAX_BUFFER


def test_corpus_has_both_dialects():
    assert len(B_FRAMES) > 500 and len(A_FRAMES) > 300


def test_ci_sized_run_has_no_findings():
    rep = fuzz(2500, seed=20261214, corpus=CORPUS, trace_every=25)
    r = rep.as_dict()
    assert r["findings"] == 0, r["first_findings"]
    assert set(r["by_mutator"]) >= set(MUTATORS) - {"overflow"}
    assert set(r["issues"]) <= {"FramingError", "DecodeError"} and r["issues"]
    assert r["telegrams"] > 2500  # the trailers (and whatever survived the damage) decode
    assert 0 < r["max_buffered"] <= MAX_BUFFER
    assert r["traced_cases"] >= 100 and r["peak_traced_mb"] < 8.0


@pytest.mark.parametrize("mutator", MUTATORS)
def test_every_mutator_on_every_dialect(mutator):
    rng = random.Random(mutator)
    n = 3 if mutator == "overflow" else 60
    for _ in range(n):
        assert_clean(make_case(rng, CORPUS, mutator))


def test_overflow_hits_the_bound_and_resyncs():
    rng = random.Random(7)
    case = make_case(rng, CORPUS, "overflow")
    case = Case(case.mutator, case.damage, case.trailer, (len(case.stream),))
    o = check_case(case)
    assert o.findings == [] and o.issues["FramingError"] >= 1


@HYP
@given(st.binary(max_size=4000), st.integers(1, 4096), st.sampled_from(B_FRAMES + A_FRAMES))
def test_random_bytes_then_a_good_frame(junk, chunk, good):
    total = len(junk) + len(good)
    chunks = tuple(min(chunk, total - k) for k in range(0, total, chunk))
    assert_clean(Case("hypothesis", junk, (good,), chunks))


@HYP
@given(
    st.lists(
        st.one_of(
            st.binary(min_size=1, max_size=300).map(frame_b),
            st.binary(min_size=1, max_size=300)
            .map(lambda b: bytes(0x20 + x % 0x5F for x in b))
            .map(frame_a),
            st.lists(
                st.sampled_from([b"sSN", b"sRA", b"sAN", b"sFA", b"LMDscandata", b"1", b"FFFF",
                                 b"+12", b"-", b"0", b"ZZZ", b"3F800000"]),
                max_size=40,
            ).map(lambda t: frame_a(b" ".join(t))),
        ),
        max_size=6,
    ),
    st.sampled_from(B_FRAMES),
)  # fmt: skip
def test_random_telegrams_decode_or_are_issues(frames, good):
    # well-framed random payloads go through the decoder: telegrams or DecodeError issues
    damage = b"".join(frames)
    assert_clean(Case("telegrams", damage, (good,), (len(damage) + len(good),)))


@HYP
@given(
    st.sampled_from(MUTATORS[:-1]),
    st.integers(0, 2**32 - 1),
    st.integers(1, 3),
)
def test_structured_mutations_of_captured_frames(mutator, seed, k):
    rng = random.Random(seed)
    stream = rng.choice(CORPUS.streams)
    i = rng.randrange(len(stream))
    victim = [f for f, _ in stream[i : i + k]]
    pool = CORPUS.by_dialect[stream[i][1]]
    damage = mutate(rng, mutator, victim, rng.choice(B_FRAMES + A_FRAMES))
    trailer = (rng.choice(pool), rng.choice(pool))
    total = len(damage) + sum(map(len, trailer))
    size = rng.choice((1, 13, 1448, total))
    chunks = tuple(min(size, total - p) for p in range(0, total, size))
    assert_clean(Case(mutator, damage, trailer, chunks))


def test_mutated_pcapng_files_only_raise_capture_errors(tmp_path):
    head = (DATA / "sick_scan_xd__example.pcapng").read_bytes()[:120_000]
    rng = random.Random(5)
    seen = {"ok": 0, "capture_error": 0}
    for n in range(40):
        data = bytearray(head)
        for _ in range(rng.randint(1, 20)):
            k = rng.randrange(len(data))
            data[k] = rng.randrange(256)
        if n % 4 == 0:
            del data[rng.randrange(len(data)) :]
        p = tmp_path / f"m{n}.pcapng"
        p.write_bytes(bytes(data))
        try:
            for item in read_capture(p):
                ev = item.telegram
                assert isinstance(ev, Telegram | ProtocolIssue)
                if isinstance(ev, ProtocolIssue):
                    assert isinstance(ev.error, RemoteProtocolError)
            seen["ok"] += 1
        except CaptureError:
            seen["capture_error"] += 1
    assert seen["ok"] + seen["capture_error"] == 40


def test_hang_guard_fires_and_keeps_an_outer_timer():
    import signal
    import time

    outer = []
    prev = signal.signal(signal.SIGALRM, lambda *_: outer.append(1))
    signal.setitimer(signal.ITIMER_REAL, 0.6)
    try:
        with pytest.raises(CaseTimeout), HangGuard(0.05):
            while True:  # a hang
                pass
        left, _ = signal.getitimer(signal.ITIMER_REAL)
        assert 0 < left < 0.6  # the outer timer goes on
        time.sleep(left + 0.2)
        assert outer == [1]
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, prev)


def test_bench_fuzz_json():
    proc = subprocess.run(
        [sys.executable, "-m", "service.cli.main", "bench", "fuzz", "--cases", "300",
         "--seed", "3", "--json"],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    r = json.loads(proc.stdout)
    assert r["kind"] == "fuzz" and r["cases"] == 300 and r["ok"] and r["findings"] == 0
    assert r["cases_per_s"] > 0 and r["max_buffered"] <= r["max_buffer"]
