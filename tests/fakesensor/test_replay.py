"""Replaying the shared captures: the recorded scans come back with fresh counters."""

from __future__ import annotations

import itertools
import json
from pathlib import Path

import pytest

from driver.cola import Dialect, request_event
from driver.cola.scandata import scan_equal
from driver.errors import CaptureError
from fakesensor.sources import ReplaySource
from tests.fakesensor.conftest import RawClient

DATA = Path(__file__).resolve().parents[1] / "data"
LMS511 = DATA / "sick_scan_xd__20210302_lms511.pcapng.json"

_REGENERATED = (
    "telegram_counter",
    "scan_counter",
    "time_since_startup_us",
    "time_of_transmission_us",
    "device_status",
    "timestamp",
)


def _same_but_counters(got, recorded) -> bool:
    return scan_equal(got, recorded.replace(**{k: getattr(got, k) for k in _REGENERATED}))


def _index_of(scan, recorded) -> int:
    hits = [i for i, r in enumerate(recorded) if _same_but_counters(scan, r)]
    assert len(hits) == 1
    return hits[0]


@pytest.mark.parametrize(
    "name",
    [
        "sick_scan_xd__20210302_lms511.pcapng.json",
        "sick_scan_xd__20210125-tim781s-scandata.pcapng.json",
        "sick_scan_xd__mrs1xxx_test01_tcp_data.json",
        "sick_scan_xd__example.pcapng",
    ],
)
def test_replay_reemits_the_recorded_scans_with_fresh_counters(fake_lms_factory, name):
    src = ReplaySource(DATA / name, pace="frequency")
    fs = fake_lms_factory(dialect="b", source=src)
    with RawClient(fs.ports[0]) as c:
        assert c.request(request_event("LMDscandata", True), Dialect.B).args == (1,)
        got = c.scans(8)
    first = _index_of(got[0], src.scans)
    for k, scan in enumerate(got):  # forward, in recorded order
        assert _same_but_counters(scan, src.scans[(first + k) % len(src)])
    assert [s.telegram_counter for s in got] == list(range(8))  # this device's own counters
    assert [s.scan_counter for s in got] == list(
        range(got[0].scan_counter, got[0].scan_counter + 8)
    )
    for a, b in itertools.pairwise(got):
        assert b.time_since_startup_us - a.time_since_startup_us == 20000  # 50 Hz pacing
    assert got[0].serial_number == src.scans[0].serial_number  # the rest is as recorded


def test_replay_loops_forward_and_drops_retransmissions(fake_lms_factory, tmp_path):
    entries = json.loads(LMS511.read_text())
    scans = [
        bytes.fromhex(e["_source"]["layers"]["tcp"]["tcp.payload"].replace(":", ""))
        for e in entries
    ]
    scans = [p for p in scans if p[8:23] == b"sSN LMDscandata"][:3]
    raw = tmp_path / "three.cola"
    raw.write_bytes(scans[0] + scans[1] + scans[1] + scans[2])  # one retransmitted copy
    src = ReplaySource(raw, pace="recorded")
    assert len(src) == 3
    fs = fake_lms_factory(dialect="a", source=src)  # a CoLa-B recording replayed in CoLa-A
    with RawClient(fs.ports[0]) as c:
        c.send(b"\x02sEN LMDscandata 1\x03")
        got = c.scans(7)
    first = _index_of(got[0], src.scans)
    assert [_index_of(s, src.scans) for s in got] == [(first + k) % 3 for k in range(7)]
    counters = [s.scan_counter for s in got]
    assert counters == list(range(counters[0], counters[0] + 7))  # no jump at the loop


def test_replay_of_garbage_is_a_capture_error(tmp_path):
    bad = tmp_path / "x.bin"
    bad.write_bytes(b"hello")
    with pytest.raises(CaptureError):
        ReplaySource(bad)
    empty = tmp_path / "e.cola"
    empty.write_bytes(b"\x02sRA SCdevicestate 1\x03")
    with pytest.raises(CaptureError):
        ReplaySource(empty)


def test_replay_paced_by_recorded_time(fake_lms_factory):
    src = ReplaySource(DATA / "sick_scan_xd__example.pcapng", pace="recorded")
    fs = fake_lms_factory(dialect="b", source=src)
    with RawClient(fs.ports[0]) as c:
        assert c.request(request_event("LMDscandata", True), Dialect.B).args == (1,)
        got = c.scans(4)
    first = _index_of(got[0], src.scans)
    for k, (a, b) in enumerate(itertools.pairwise(got)):
        gap_us = src.interval(first + k) * 1e6  # the recorded gap (TiM781S: ~66.7 ms, 15 Hz)
        assert abs((b.time_since_startup_us - a.time_since_startup_us) - gap_us) <= 2
        assert 60000 < gap_us < 75000
