"""Slow, stuck or absent subscribers never stall the driver (issue 5), over the real chain: the
fake LMS100 on loopback TCP -> the driver -> the serve pipeline -> zenoh on 127.0.0.1.

The driver side is judged by counts, not by time: the device's writer queue never dropped a scan
(it would if the driver stopped reading), the driver saw no gap in the device's scan counters,
and every scan the driver acquired was published or counted as a mailbox drop. A subscriber that
joins late gets the next scan, not an old one.
"""

from __future__ import annotations

import os
import signal
import threading
import time

import msgpack
import pytest
import zenoh

from fakesensor.server import FakeSensor
from service.cli.serve import build_pipeline
from service.config import SensorSettings

from .conftest import Collector, release_stuck_subscriber, start_stuck_subscriber


@pytest.fixture
def sensor(fake_lms_factory):
    return fake_lms_factory()


def _pipeline(session, fs: FakeSensor, name: str):
    settings = SensorSettings(name=name, url=f"tcp://127.0.0.1:{fs.ports[0]}", step_deg=0.5)
    return build_pipeline(session, settings, allow_config_writes=False, status_period=0.2)


def _wait_streaming(pipeline, timeout: float = 20.0) -> None:
    deadline = time.monotonic() + timeout
    while pipeline._lines_out < 5:
        assert time.monotonic() < deadline, pipeline.status()
        assert pipeline.running, pipeline.status()
        time.sleep(0.02)


@pytest.mark.skipif(not hasattr(signal, "SIGSTOP"), reason="needs SIGSTOP")
def test_slow_stuck_and_absent_subscribers_never_stall_the_driver(
    sensor, daemon_session, client_factory
):
    session, ep = daemon_session
    healthy = Collector()
    client_factory(ep).declare_subscriber(
        "scanseg/subs/lines", zenoh.handlers.Callback(healthy.on_sample)
    )
    slow_calls = [0]

    def sleepy(_s: zenoh.Sample) -> None:  # a callback that takes 4 scan periods per sample
        slow_calls[0] += 1
        time.sleep(0.08)

    client_factory(ep).declare_subscriber("scanseg/subs/*", zenoh.handlers.Callback(sleepy))
    stuck = start_stuck_subscriber(ep)
    pipeline = _pipeline(session, sensor, "subs")
    try:
        pipeline.start()
        _wait_streaming(pipeline)
        assert stuck.stdout.readline().strip() == "ready"
        os.kill(stuck.pid, signal.SIGSTOP)
        st0 = sensor.stats()
        in0 = pipeline._scans_in
        time.sleep(3.0)
        st1 = sensor.stats()
        in1 = pipeline._scans_in
        status = pipeline.status()
        assert pipeline.stop(timeout=1.5)  # no put is stuck behind the stuck subscriber
    finally:
        release_stuck_subscriber(stuck)
    produced = st1.scans_produced - st0.scans_produced
    assert produced > 50
    # the driver kept reading at the device's rate: nothing piled up in the device, no counter gap
    assert st1.scans_dropped == st0.scans_dropped == 0, st1
    assert status.source["lost_scans"] == 0 and status.reconnects == 0, status
    assert in1 - in0 >= produced - 3  # ... and it acquired (about) every scan the device measured
    # every scan acquired was published or counted as dropped
    assert pipeline._lines_out + status.drops["mailbox"] + status.drops["segment_errors"] >= (
        pipeline._scans_in - 1
    )
    # the healthy subscriber got (almost) every lines message; the slow one got far fewer
    assert healthy.wait_for(lambda c: len(c.of("/lines")) >= 0.9 * pipeline._lines_out, 10)
    assert 0 < slow_calls[0] < len(healthy.of("/lines"))  # it was slow (and its share dropped)


def test_no_subscriber_at_all(sensor, daemon_session):
    session, _ep = daemon_session
    pipeline = _pipeline(session, sensor, "alone")
    try:
        pipeline.start()
        _wait_streaming(pipeline)
        st0, in0 = sensor.stats(), pipeline._scans_in
        time.sleep(1.0)
        st1, in1 = sensor.stats(), pipeline._scans_in
        status = pipeline.status()
    finally:
        assert pipeline.stop(timeout=1.5)
    assert st1.scans_dropped == 0 and status.source["lost_scans"] == 0
    assert in1 - in0 >= (st1.scans_produced - st0.scans_produced) - 3
    assert status.drops["publish"] == 0


def test_a_late_subscriber_gets_the_next_scan(sensor, daemon_session, client_factory):
    session, ep = daemon_session
    pipeline = _pipeline(session, sensor, "late")
    got: list[tuple[float, int]] = []
    lock = threading.Lock()
    first = threading.Event()

    def on_scan(s: zenoh.Sample) -> None:
        with lock:
            got.append((time.monotonic(), int(msgpack.unpackb(s.payload.to_bytes())["seq"])))
        first.set()

    try:
        pipeline.start()
        _wait_streaming(pipeline)
        time.sleep(0.5)  # the stream has been running for a while when the subscriber joins
        joined_seq = pipeline._scans_in  # the seq of the next scan acquired
        joined = time.monotonic()
        late = client_factory(ep)
        late.declare_subscriber("scanseg/late/scan", zenoh.handlers.Callback(on_scan))
        assert first.wait(10.0)
        time.sleep(0.3)
        with lock:
            seqs = [s for _, s in got]
            t_first = got[0][0]
    finally:
        assert pipeline.stop(timeout=1.5)
    # no history is replayed: the first scan it got was published after it joined ...
    assert seqs[0] >= joined_seq - 1, (seqs[:5], joined_seq)
    assert t_first > joined
    # ... and from then on it gets the stream (seq increasing, no replays)
    assert seqs == sorted(seqs) and len(set(seqs)) == len(seqs) and len(seqs) >= 5
