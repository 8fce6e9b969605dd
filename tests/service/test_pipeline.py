"""The pipeline in-process: a synthetic LMS100 -> mailbox -> real segmenter -> real zenoh."""

from __future__ import annotations

import contextlib
import math
import threading
import time

import numpy as np
import pytest
import zenoh

from segmenter import make_segmenter
from service import schema
from service.pipeline import STAGES, Mailbox, Pipeline, StageMeter, percentiles_ms, quantiles
from service.publisher import ConfigStore, SensorPublisher
from service.sources import SyntheticSource

from .conftest import Collector, wait_matching


def test_mailbox_keeps_the_newest_and_counts_what_it_replaced():
    box: Mailbox[int] = Mailbox()
    assert box.get(timeout=0) is None
    assert box.put(1) is True
    assert box.put(2) is False and box.put(3) is False
    assert box.dropped == 2
    assert box.get() == 3 and box.get(timeout=0) is None
    box.put(4)
    box.close()
    assert box.get() == 4  # delivered before the close is seen
    assert box.get() is None and box.closed
    assert box.put(5) is False and box.dropped == 3


def test_mailbox_of_depth_two_absorbs_a_burst_and_hands_out_oldest_first():
    box: Mailbox[int] = Mailbox(2)
    assert box.put(1) is True and box.put(2) is True  # two back to back: nothing lost
    assert len(box) == 2 and box.dropped == 0
    assert box.put(3) is False  # full: the oldest (1) goes, counted
    assert box.dropped == 1
    assert box.get() == 2 and box.get() == 3 and box.get(timeout=0) is None
    box.put(4)
    box.put(5)
    box.close()
    assert box.get() == 4 and box.get() == 5 and box.get() is None  # delivered before the close


def test_mailbox_depth_must_be_positive():
    with pytest.raises(ValueError, match="depth"):
        Mailbox(0)


def test_mailbox_put_does_not_wait_for_the_taker():
    box: Mailbox[int] = Mailbox()
    done = threading.Event()

    def producer() -> None:
        for i in range(10_000):
            box.put(i)
        done.set()

    t = threading.Thread(target=producer)
    t.start()
    t.join(30)
    assert done.is_set()  # nobody took anything, and the producer still finished
    assert box.dropped == 9_999 and box.get() == 9_999


def test_percentiles():
    p = percentiles_ms([0.001] * 98 + [0.010, 0.020])
    assert p["p50"] == 1.0 and p["max"] == 20.0 and p["n"] == 100
    assert math.isnan(percentiles_ms([])["p50"])


def test_quantiles_are_numpys_linear_percentiles():
    rng = np.random.default_rng(0)
    for n in (1, 2, 3, 4, 7, 100, 1000):
        a = rng.random((n, 6))
        p50, p99, top = quantiles(a)
        ref = np.percentile(a, [50, 99], axis=0)
        assert np.allclose(p50, ref[0], rtol=0, atol=1e-15)
        assert np.allclose(p99, ref[1], rtol=0, atol=1e-15)
        assert top == a.max(axis=0).tolist()


def test_stage_meter_keeps_the_last_window_per_stage():
    meter = StageMeter(window=4)
    assert meter.percentiles_ms() == {}
    for i in range(6):  # the first two fall out of the window
        meter.add(tuple(float(i + k) / 1000 for k in range(len(STAGES))))
    p = meter.percentiles_ms()
    assert list(p) == list(STAGES) and all(v["n"] == 4 for v in p.values())
    assert p["receive"]["max"] == 5.0 and p["receive"]["p50"] == 3.5
    assert p["put"]["max"] == 10.0


def _pipeline(session, source, prefix="scanseg/front", name="front", segment=None, **kw):
    store = ConfigStore({"name": name, "step_deg": source.step_deg})
    pub = SensorPublisher(session, prefix, store)
    segment = make_segmenter("hybrid") if segment is None else segment
    return Pipeline(name, lambda: source, pub, segment, **kw), pub


def _collect(client_factory, ep, key: str) -> Collector:
    """A subscriber on ``key`` in a session of its own."""
    col = Collector()
    client_factory(ep).declare_subscriber(key, zenoh.handlers.Callback(col.on_sample))
    return col


@pytest.mark.parametrize("handoff", ["thread", "inline"])
def test_lines_arrive_for_every_scan_with_fields_and_units(daemon_session, client_factory, handoff):
    session, ep = daemon_session
    col = _collect(client_factory, ep, "scanseg/front/*")
    n = 40
    source = SyntheticSource("office", rate_hz=50, step_deg=1.0, count=n, cache=8)
    pipeline, pub = _pipeline(session, source, status_period=0.2, handoff=handoff)
    assert len(pipeline._threads) == (3 if handoff == "thread" else 2)
    wait_matching(pub._lines)
    wait_matching(pub._scan)
    pipeline.start()
    try:
        assert col.wait_for(lambda c: len(c.of("/lines")) + pipeline._mailbox.dropped >= n)
        assert col.wait_for(lambda c: len(c.of("/scan")) + pipeline._mailbox.dropped >= n)
        assert col.wait_for(lambda c: len(c.of("/status")) >= 1)
    finally:
        assert pipeline.stop()
    scans = {m.seq: m for m in (schema.unpack(k, b) for k, b, _ in col.of("/scan"))}
    lines = [schema.unpack(k, b) for k, b, _ in col.of("/lines")]
    dropped = pipeline._mailbox.dropped
    assert pipeline._scans_in == n and len(lines) + dropped == n
    assert {m.scan_seq for m in lines} == set(scans)  # a lines message for every scan sent
    assert len(lines) >= 1
    for msg in lines:
        scan = scans[msg.scan_seq]
        assert msg.v == 1 and msg.sensor == "front" and msg.seq == msg.scan_seq
        assert msg.stamp == scan.stamp and msg.scan_time == scan.scan_time
        assert scan.ranges.shape == (271,) and scan.ranges.dtype == np.float32
        assert scan.angle_increment == math.radians(1.0)
        assert scan.angle_min == -0.75 * math.pi and scan.range_max == 20.0
        assert scan.scan_period == 0.02 and scan.scan_time < scan.stamp
        assert len(msg.lines) >= 4  # the office has walls all around
        xy = np.stack(
            [scan.ranges * np.cos(scan.angles), scan.ranges * np.sin(scan.angles)], axis=1
        )
        for line in msg.lines:
            # endpoints are metres in the sensor frame: near the scan's own points
            for p in (line.start, line.end):
                assert np.nanmin(np.hypot(*(xy - p).T)) < 0.1, (line, p)
            assert 0 <= line.first_beam < line.last_beam < 271
            assert line.n_inliers >= 2 and 0 <= line.rms < 0.1 and line.rho >= 0
            assert -math.pi < line.alpha <= math.pi
            c = np.array(line.covariance)
            assert c.shape == (2, 2) and c[0, 0] >= 0 and c[1, 1] >= 0
    status = [schema.unpack(k, b) for k, b, _ in col.of("/status")]
    last = status[-1]
    assert last.sensor == "front" and last.config["step_deg"] == 1.0
    assert last.device is not None and last.device["device_name"].startswith("LMS100")
    assert last.scans_in <= n and set(last.drops) >= {"mailbox", "publish"}
    assert last.latency_ms["n"] >= 1 and last.latency_ms["p50"] > 0
    assert last.segment_ms["n"] >= 1 and 0 < last.segment_ms["p50"] <= last.latency_ms["max"]
    assert last.rss_bytes > 10_000_000 and last.cpu >= 0


def test_two_pipelines_share_one_session(daemon_session, client_factory):
    session, ep = daemon_session
    col = _collect(client_factory, ep, "scanseg/**")
    made = []
    for name in ("front", "rear"):
        src = SyntheticSource("corridor", rate_hz=50, step_deg=1.0, count=10, cache=4)
        made.append(_pipeline(session, src, prefix=f"scanseg/{name}", name=name))
    for p, pub in made:
        wait_matching(pub._lines)
        p.start()
    try:
        for name in ("front", "rear"):
            assert col.wait_for(lambda c, name=name: len(c.of(f"{name}/lines")) >= 3)
    finally:
        for p, _ in made:
            p.request_stop()
        for p, _ in made:
            assert p.join()
    for name in ("front", "rear"):
        msgs = [schema.unpack(k, b) for k, b, _ in col.of(f"scanseg/{name}/lines")]
        assert {m.sensor for m in msgs} == {name}


def test_stop_before_the_source_ends_is_clean(daemon_session):
    session, _ = daemon_session
    source = SyntheticSource("hall", rate_hz=50, step_deg=1.0, cache=2)  # endless
    pipeline, pub = _pipeline(session, source)
    pipeline.start()
    assert pipeline.running
    assert pipeline.stop(timeout=1.5)
    assert not pipeline.running and source.stats.state == "stopped"
    assert not pub._thread.is_alive()
    st = pipeline.status()
    assert st.state == "stopped" and st.error is None


def test_a_failing_source_is_reported_in_status(daemon_session):
    session, _ = daemon_session
    store = ConfigStore({"name": "front"})
    pub = SensorPublisher(session, "scanseg/front", store)
    ended = threading.Event()

    def opener():
        return SyntheticSource("no-such-scene")

    pipeline = Pipeline(
        "front", opener, pub, make_segmenter("hybrid"), on_exit=lambda _p: ended.set()
    )
    pipeline.start()
    assert ended.wait(10)
    st = pipeline.status()
    assert pipeline.failed and st.state == "failed" and "no-such-scene" in (st.error or "")
    assert pipeline.join()


@contextlib.contextmanager
def _lab_streaming(session, client_factory, ep):
    """An endless pipeline of the lab scene, started once its lines have a subscriber; yields
    ``(pipeline, publisher, that subscriber)`` once 10 lines reached it; stops it on exit."""
    early = _collect(client_factory, ep, "scanseg/front/lines")
    pipeline, pub = _pipeline(session, SyntheticSource("lab", rate_hz=50, step_deg=1.0, cache=4))
    wait_matching(pub._lines)
    pipeline.start()
    try:
        assert early.wait_for(lambda c: len(c.of("/lines")) >= 10)
        yield pipeline, pub, early
    finally:
        assert pipeline.stop()


def test_a_late_subscriber_gets_the_next_scan(daemon_session, client_factory):
    session, ep = daemon_session
    with _lab_streaming(session, client_factory, ep) as (_, _, early):
        joined_after = schema.unpack_lines(early.of("/lines")[-1][1]).scan_seq
        late = _collect(client_factory, ep, "scanseg/front/lines")
        assert late.wait_for(lambda c: len(c.of("/lines")) >= 3)
    first = schema.unpack_lines(late.of("/lines")[0][1])
    assert first.scan_seq > joined_after  # no stale history, the stream goes on for it


def test_scans_are_packed_only_while_someone_subscribes_to_them(daemon_session, client_factory):
    session, ep = daemon_session
    with _lab_streaming(session, client_factory, ep) as (pipeline, pub, _lines):
        assert pipeline._scans_out == 0 and not pub.scan_wanted()  # lines, but no scan packed
        scans = _collect(client_factory, ep, "scanseg/front/scan")
        assert scans.wait_for(lambda c: len(c.of("/scan")) >= 5)
    assert pipeline._scans_out >= 5
    assert all(isinstance(schema.unpack(k, b), schema.ScanMsg) for k, b, _ in scans.of("/scan"))


def test_scan_wanted_follows_subscribers_coming_and_going(daemon_session, client_factory):
    """``scan_wanted`` is kept by zenoh's matching events: it turns on when a subscriber of the
    scans comes and off when it goes."""
    session, ep = daemon_session

    def until(pred) -> bool:
        deadline = time.monotonic() + 10.0
        while not pred():
            if time.monotonic() > deadline:
                return False
            time.sleep(0.01)
        return True

    pub = SensorPublisher(session, "scanseg/front", ConfigStore({"name": "front"}))
    try:
        assert not pub.scan_wanted()
        sub = client_factory(ep).declare_subscriber("scanseg/front/scan", lambda _s: None)
        assert until(pub.scan_wanted)
        sub.undeclare()
        assert until(lambda: not pub.scan_wanted())
    finally:
        pub.close()


def test_a_bug_on_one_scan_does_not_stop_the_worker(daemon_session, client_factory, caplog):
    """An unexpected exception (not a ScansegError) on some scans is logged and counted; the
    scans after it still get their lines."""
    session, ep = daemon_session
    col = _collect(client_factory, ep, "scanseg/front/lines")
    n = 30
    source = SyntheticSource("office", rate_hz=50, step_deg=1.0, count=n, cache=8)
    segment = make_segmenter("hybrid")
    calls = {"n": 0}

    class Flaky:
        def rows(self, ranges, angles):
            calls["n"] += 1
            if calls["n"] % 3 == 1:
                raise IndexError("a bug in the segmenter")
            return segment.rows(ranges, angles)

    pipeline, pub = _pipeline(session, source, segment=Flaky(), status_period=0.2)
    wait_matching(pub._lines)
    pipeline.start()
    try:
        assert col.wait_for(
            lambda c: len(c.of("/lines")) + pipeline._mailbox.dropped + calls["n"] // 3 >= n
        )
    finally:
        assert pipeline.stop()
    failed = pipeline.status().drops["segment_errors"]
    assert failed >= 1 and failed == (calls["n"] + 2) // 3
    # every scan that did not fail got its lines (the last ones may still be on their way)
    assert col.wait_for(lambda c: len(c.of("/lines")) >= calls["n"] - failed)
    lines = [schema.unpack(k, b) for k, b, _ in col.of("/lines")]
    assert len(lines) == calls["n"] - failed >= 1
    assert "a bug in the segmenter" in caplog.text


class _SilentSource:
    """A source that connects but never yields a scan (a sensor that stopped sending)."""

    step_deg = 1.0
    stats = None
    identity = None

    def __init__(self) -> None:
        self._stop = threading.Event()

    def scans(self):
        self._stop.wait(30)
        return iter(())

    def stop(self) -> None:
        self._stop.set()


def test_status_keeps_coming_without_scans_and_stop_is_prompt(daemon_session, client_factory):
    session, ep = daemon_session
    col = _collect(client_factory, ep, "scanseg/front/status")
    store = ConfigStore({"name": "front"})
    pub = SensorPublisher(session, "scanseg/front", store)
    wait_matching(pub._status)
    pipeline = Pipeline("front", _SilentSource, pub, make_segmenter("hybrid"), status_period=0.1)
    pipeline.start()
    try:
        # no scan ever ends, so each status comes after the period plus the wait for a scan
        assert col.wait_for(lambda c: len(c.of("/status")) >= 3)
    finally:
        t0 = time.monotonic()
        assert pipeline.stop()
        assert time.monotonic() - t0 < 1.5
    st = [schema.unpack(k, b) for k, b, _ in col.of("/status")]
    assert [m.seq for m in st] == sorted(m.seq for m in st) and st[0].scans_in == 0


def test_as_dict_is_plain_msgpack_data_without_passwords():
    from dataclasses import dataclass

    from service.sources import as_dict

    @dataclass(frozen=True)
    class Inner:
        level: np.int64
        password: str = "secret"

    @dataclass(frozen=True)
    class Outer:
        name: str
        flags: tuple[str, ...]
        inner: Inner
        when: object

    d = as_dict(Outer("front", ("error",), Inner(np.int64(3)), when=1.5j))
    assert d == {"name": "front", "flags": ["error"], "inner": {"level": 3}, "when": "1.5j"}
    assert type(d["inner"]["level"]) is int and as_dict(None) is None
