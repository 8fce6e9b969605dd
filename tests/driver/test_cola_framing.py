"""Framing and resynchronisation of ColaConnection (cola-lms1xx.md 8.1) on real captured bytes.

Every path is fed three ways: whole, split at every byte boundary, and one byte at a time.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from driver.cola.framing import (
    EOF,
    NEED_DATA,
    ColaConnection,
    ProtocolIssue,
    encode_telegram,
    frame_a,
    frame_b,
)
from driver.cola.telegram import Dialect, Role, Telegram, request_read
from driver.errors import DecodeError, FramingError

DATA = Path(__file__).resolve().parents[1] / "data"
JSON_CAPTURES = sorted(DATA.glob("*.json"))


def frames_of(path: Path) -> list[bytes]:
    entries = json.loads(path.read_text())
    return [
        bytes.fromhex(e["_source"]["layers"]["tcp"]["tcp.payload"].replace(":", ""))
        for e in entries
    ]


LMS511 = frames_of(DATA / "sick_scan_xd__20210302_lms511.pcapng.json")
RMS = frames_of(DATA / "sick_scan_xd__20221018_rms_1xxx_ascii_rms2_objects.pcapng.json")
LIDINPUT_111 = frame_b(b"sRA LIDinputstate " + bytes.fromhex("0001 00000000 02020202 0000"))


def feed(chunks, role: Role = Role.MONITOR, eof: bool = True):
    conn = ColaConnection(role)
    out: list[Telegram | ProtocolIssue] = []
    for c in chunks:
        if not c:
            continue
        conn.receive_data(c)
        out.extend(conn.events())
    if eof:
        conn.receive_data(b"")
        out.extend(conn.events())
        assert conn.next_event() is EOF
    return out, conn


def tels(events):
    return [e for e in events if isinstance(e, Telegram)]


def issues(events):
    return [e for e in events if isinstance(e, ProtocolIssue)]


def every_split(stream: bytes):
    for k in range(len(stream) + 1):
        yield [stream[:k], stream[k:]]


def bytewise(stream: bytes):
    return [stream[k : k + 1] for k in range(len(stream))]


@pytest.mark.parametrize("path", JSON_CAPTURES, ids=[p.name for p in JSON_CAPTURES])
def test_every_capture_frames_exactly(path):
    frames = frames_of(path)
    stream = b"".join(frames)
    events, conn = feed([stream])
    assert issues(events) == []
    assert len(events) == len(frames)
    assert conn.stats.garbage_bytes == 0 and conn.buffered == 0
    # each telegram re-encodes to its own frame, byte for byte
    for ev, fr in zip(events, frames, strict=True):
        assert encode_telegram(ev, ev.dialect) == fr


def test_capture_in_odd_chunks_equals_whole():
    stream = b"".join(LMS511[:120])
    whole, _ = feed([stream])
    chunks = [stream[k : k + 997] for k in range(0, len(stream), 997)]
    split, _ = feed(chunks)
    assert [e.command for e in split] == [e.command for e in whole]
    assert len(split) == 120


def test_one_byte_at_a_time_real_frames():
    stream = b"".join(LMS511[:60]) + b"".join(RMS) + LMS511[130]  # B, then A, then a B scan
    events, conn = feed(bytewise(stream))
    assert issues(events) == []
    assert len(events) == 60 + len(RMS) + 1
    assert [e.dialect for e in events] == [Dialect.B] * 60 + [Dialect.A] * len(RMS) + [Dialect.B]
    assert conn.stats.frames_a == len(RMS) and conn.stats.frames_b == 61


@pytest.mark.parametrize(
    "stream",
    [
        LIDINPUT_111 + LMS511[4] + RMS[3],
        RMS[5] + LMS511[21] + RMS[7],
        LMS511[0] + LIDINPUT_111,
    ],
    ids=["lidinput-b-a", "a-field-a", "b-lidinput"],
)
def test_every_split_point(stream):
    expected, _ = feed([stream])
    assert (issues(expected) == [] and len(expected) == 3) or len(expected) == 2
    for chunks in every_split(stream):
        got, conn = feed(chunks)
        assert [(e.command, e.args, e.dialect) for e in got] == [
            (e.command, e.args, e.dialect) for e in expected
        ]
        assert conn.stats.garbage_bytes == 0


def test_payload_with_02020202_is_consumed_by_length():
    (t,), _ = feed([LIDINPUT_111])
    assert t.args == (1, 0, 2, 2, 2, 2, None)
    got, _ = feed(bytewise(LIDINPUT_111 + LIDINPUT_111))
    assert len(got) == 2 and all(isinstance(e, Telegram) for e in got)


def test_garbage_before_and_between_frames():
    a, b = LMS511[2], LMS511[3]
    stream = b"hello\xff\x00" + a + b"\x03\x03xyz" + b
    for chunks in ([stream], bytewise(stream)):
        events, conn = feed(chunks)
        assert [type(e) for e in events] == [ProtocolIssue, Telegram, ProtocolIssue, Telegram]
        g1, g2 = issues(events)
        assert (g1.offset, g1.length, g1.raw) == (0, 7, b"hello\xff\x00")
        assert (g2.offset, g2.length, g2.raw) == (7 + len(a), 5, b"\x03\x03xyz")
        assert isinstance(g1.error, FramingError)
        assert (g1.dialect, g1.payload, g2.dialect, g2.payload) == (None,) * 4  # not frames
        assert conn.stats.garbage_bytes == 12


def test_bad_checksum_resumes_at_declared_end():
    a, b, c = LMS511[4], LMS511[5], LMS511[6]
    bad = bytearray(b)
    bad[12] ^= 0x40  # corrupt one payload byte; LEN is intact
    stream = a + bytes(bad) + c
    for chunks in ([stream], bytewise(stream), [stream[:30], stream[30:]]):
        events, conn = feed(chunks)
        assert [type(e) for e in events] == [Telegram, ProtocolIssue, Telegram]
        issue = events[1]
        assert "checksum" in str(issue.error) and issue.offset == len(a)
        assert issue.length == len(b) and issue.raw == bytes(bad)
        assert conn.stats.bad_checksums == 1
        assert events[2].command == "sRN SCdevicestate"


def test_bad_crc_byte_only():
    a, b = LMS511[4], LMS511[5]
    bad = a[:-1] + bytes([a[-1] ^ 1])
    events, conn = feed([bad + b])
    assert [type(e) for e in events] == [ProtocolIssue, Telegram]
    assert conn.stats.bad_checksums == 1


def test_corrupt_length_resyncs_inside_the_claimed_bytes():
    a, b, c = LMS511[20], LMS511[21], LMS511[22]  # sRN field000, sRA field000, sRN field001
    bad = bytearray(a)
    bad[7] += 40  # LEN now claims bytes of the next frames
    stream = bytes(bad) + b + c
    for chunks in ([stream], bytewise(stream)):
        events, conn = feed(chunks)
        got = tels(events)
        assert [t.command for t in got] == ["sRA field000", "sRN field001"]
        assert conn.stats.bad_checksums == 1
        # every byte is accounted for exactly once
        covered = sum(e.length for e in issues(events))
        assert covered == len(a)


def test_truncated_frame_then_a_good_one():
    a, b = LMS511[130], LMS511[6]  # a scan cut in half, then a short frame
    stream = a[: len(a) // 2] + b + LMS511[7]
    events, conn = feed([stream])
    got = tels(events)
    assert [t.command for t in got][-2:] == ["sRN SCdevicestate", "sRA SCdevicestate"]
    assert conn.stats.bad_checksums == 1 or conn.stats.truncated == 1


def test_truncated_at_eof():
    a = LMS511[130]
    for cut in (3, 8, 12, 500):
        events, conn = feed([LMS511[0] + a[:cut]])
        assert isinstance(events[0], Telegram)
        found = issues(events)
        assert found[0].offset == len(LMS511[0]) and sum(i.length for i in found) == cut
        assert "truncated" in str(found[0].error)
        assert conn.stats.truncated == 1
    events, _ = feed([b"\x02sRN SCdevice"])
    assert "truncated" in str(issues(events)[0].error)


@pytest.mark.parametrize("length", [0, 0x10001, 0x7FFFFFFF])
def test_giant_or_zero_length_resyncs(length):
    bogus = b"\x02\x02\x02\x02" + length.to_bytes(4, "big") + b"sRA junk"
    stream = bogus + LMS511[6] + LMS511[7]
    for chunks in ([stream], bytewise(stream)):
        events, conn = feed(chunks)
        assert [t.command for t in tels(events)] == ["sRN SCdevicestate", "sRA SCdevicestate"]
        assert conn.stats.bad_lengths >= 1
        assert sum(e.length for e in issues(events)) == len(bogus)


def test_mixed_dialects_in_one_stream():
    stream = b""
    expect = []
    for k in range(10):
        t = request_read(f"field{k:03d}")
        d = Dialect.A if k % 2 else Dialect.B
        stream += encode_telegram(t, d)
        expect.append((t.command, d))
    for chunks in ([stream], bytewise(stream)):
        events, _ = feed(chunks, Role.DEVICE)
        assert [(e.command, e.dialect) for e in events] == expect


def test_cola_a_restart_and_nonprintable():
    # a new STX restarts the telegram; a control byte inside kills the candidate
    stream = b"\x02sRN SCdev\x02sRN STlms\x03\x02sRN A\x01B\x03\x02sRN Run\x03"
    for chunks in ([stream], bytewise(stream)):
        events, _conn = feed(chunks, Role.DEVICE)
        assert [t.command for t in tels(events)] == ["sRN STlms", "sRN Run"]
        assert [(i.offset, i.length) for i in issues(events)] == [(0, 10), (21, 9)]


def test_cola_a_too_long_is_dropped():
    stream = b"\x02sRN " + b"x" * 70000 + b"\x03" + b"\x02sRN Run\x03"
    events, conn = feed([stream[k : k + 4096] for k in range(0, len(stream), 4096)])
    assert [t.command for t in tels(events)] == ["sRN Run"]
    assert conn.stats.overflows == 1


def test_wrong_direction_is_an_issue_not_a_crash():
    events, _conn = feed([LMS511[0] + LMS511[1]], Role.CLIENT)
    assert isinstance(events[0], ProtocolIssue) and isinstance(events[0].error, DecodeError)
    assert "sMN" in str(events[0].error) and events[0].raw == LMS511[0]
    assert events[1].command == "sAN SetAccessMode"
    events, _ = feed([LMS511[0] + LMS511[1]], Role.DEVICE)
    assert events[0].command == "sMN SetAccessMode" and isinstance(events[1], ProtocolIssue)


def test_well_framed_bad_args_is_a_decode_issue():
    frame = frame_b(b"sRA SCdevicestate \x00\x01")  # one byte too many
    events, conn = feed([frame + LMS511[7]], Role.CLIENT)
    assert isinstance(events[0], ProtocolIssue) and "left over" in str(events[0].error)
    assert events[0].raw == frame
    assert (events[0].dialect, events[0].payload) == (Dialect.B, b"sRA SCdevicestate \x00\x01")
    assert conn.stats.decode_errors == 1 and events[1].args == (0,)
    text = frame_a(b"sMN SetAccessMode 3 zz")
    for chunks in ([text], bytewise(text)):
        (issue,), _ = feed(chunks, Role.DEVICE)
        assert (issue.dialect, issue.payload) == (Dialect.A, b"sMN SetAccessMode 3 zz")


def test_unknown_kind_is_a_decode_issue():
    events, _ = feed([frame_b(b"sXY foo") + b"\x02sZZ bar\x03"])
    assert len(issues(events)) == 2


def test_need_data_and_offsets_survive_compaction():
    conn = ColaConnection(Role.CLIENT)
    assert conn.next_event() is NEED_DATA
    scan = LMS511[130]
    total = 0
    for _ in range(300):  # ~1 MB through the buffer, compacted many times
        conn.receive_data(scan)
        total += len(scan)
        (ev,) = list(conn.events())
        assert isinstance(ev, Telegram)
    conn.receive_data(b"zz")
    conn.receive_data(b"")
    (issue,) = list(conn.events())
    assert issue.offset == total and issue.length == 2
    assert conn.next_event() is EOF


def test_buffer_overflow_drops_and_reports():
    conn = ColaConnection(Role.CLIENT, max_buffer=1 << 17)
    conn.receive_data(b"\x02" + b"y" * 200000)  # never drained: overflow
    conn.receive_data(LMS511[7])
    events = list(conn.events())
    assert conn.stats.overflows == 1
    assert tels(events)[-1].command == "sRA SCdevicestate"


def test_a_chunk_larger_than_the_buffer_loses_nothing():
    stream = b"".join(LMS511) * 4  # ~2.5 MB in one receive_data, max_buffer 1 MiB
    conn = ColaConnection(Role.MONITOR)
    conn.receive_data(stream)
    events = list(conn.events())
    assert len(events) == 4 * len(LMS511) and not issues(events)
    assert conn.stats.overflows == 0 and conn.buffered == 0


STREAM_FRAMES = LMS511[:30] + RMS[:10] + [LIDINPUT_111]


@settings(max_examples=60, deadline=None)
@given(
    order=st.permutations(range(len(STREAM_FRAMES))),
    cuts=st.lists(st.integers(1, 400), min_size=1, max_size=40),
    junk=st.lists(st.binary(max_size=12).map(lambda b: b.replace(b"\x02", b"")), max_size=41),
)
def test_random_chunking_and_garbage_never_lose_a_frame(order, cuts, junk):
    frames = [STREAM_FRAMES[k] for k in order]
    parts = []
    for k, fr in enumerate(frames):
        parts.append(junk[k] if k < len(junk) else b"")
        parts.append(fr)
    stream = b"".join(parts)
    chunks, pos, k = [], 0, 0
    while pos < len(stream):
        step = cuts[k % len(cuts)]
        chunks.append(stream[pos : pos + step])
        pos += step
        k += 1
    events, conn = feed(chunks)
    got = [e for e in events if isinstance(e, Telegram)]
    assert [encode_telegram(t, t.dialect) for t in got] == frames
    assert conn.stats.garbage_bytes == sum(len(j) for j in junk[: len(frames)])


def test_truncated_header_overlapping_a_real_frame():
    # "02020202 0000" then a real frame: the bogus LEN (0x0202...) never completes; at EOF the
    # real frame that starts inside the bogus header is still found
    real = LMS511[6]
    events, conn = feed([b"\x02\x02\x02\x02\x00\x00" + real])
    assert [t.command for t in tels(events)] == ["sRN SCdevicestate"]
    assert sum(i.length for i in issues(events)) == 6 and conn.stats.truncated == 1


def _junk(n: int, seed: int = 7) -> bytes:
    """``n`` random bytes with no 0x02: never a frame start, so nothing closes the stretch."""
    import random

    rng = random.Random(seed)
    return bytes(b if b != 2 else 3 for b in rng.randbytes(n))


JUNK = _junk(3 * 65536 + 1000)


@pytest.mark.parametrize(
    "chunking",
    [
        lambda s: [s],
        lambda s: [s[:100_001], s[100_001:]],
        lambda s: [s[k : k + 1500] for k in range(0, len(s), 1500)],
        bytewise,
    ],
    ids=["whole", "split", "1500", "bytewise"],
)
def test_junk_that_never_frames_is_reported_while_it_comes(chunking):
    # no EOF: a sensor that keeps sending junk; each full 64 KiB stretch is reported at once
    events, conn = feed(chunking(JUNK), Role.CLIENT, eof=False)
    got = issues(events)
    assert [(i.offset, i.length) for i in got] == [(k * 65536, 65536) for k in range(3)]
    assert all(isinstance(i.error, FramingError) and not tels(events) for i in got)
    assert b"".join(i.raw for i in got) == JUNK[: 3 * 65536]
    assert conn.stats.garbage_bytes == len(JUNK)  # counted as it came, reported or not
    assert conn.garbage_pending == 1000 and conn.unframed == 0
    # a frame start closes the rest of the stretch; the telegram after it still decodes
    conn.receive_data(frame_a(b"sRA SCdevicestate 1"))
    rest = list(conn.events())
    assert [(i.offset, i.length) for i in issues(rest)] == [(3 * 65536, 1000)]
    assert [t.command for t in tels(rest)] == ["sRA SCdevicestate"]
    assert conn.garbage_pending == 0


@pytest.mark.parametrize("split", [False, True])
def test_a_frame_that_never_ends_is_unframed_until_its_bound(split):
    start = b"\x02sRA LMDscandata " + b"1" * 40_000  # printable, no ETX (yet)
    chunks = [*bytewise(start[:300]), start[300:]] if split else [start]
    events, conn = feed(chunks, Role.CLIENT, eof=False)
    assert events == [] and conn.unframed == len(start) and conn.garbage_pending == 0
    conn.receive_data(b"1" * 30_000)  # past the 64 KiB bound: dropped as an overflow
    (issue,) = issues(list(conn.events()))
    assert issue.offset == 0 and issue.length >= 65536 and conn.stats.overflows == 1
    assert conn.unframed < 65536
