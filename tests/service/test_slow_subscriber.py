"""A frozen subscriber (SIGSTOP, socket open) must not stall the pipeline: the acquisition takes
every scan, what the worker could not take is counted, other subscribers keep receiving, and
the pipeline still stops at once (a BLOCK publisher would wait 5 s per put behind it)."""

from __future__ import annotations

import os
import signal

import pytest
import zenoh

from segmenter import make_segmenter
from service.pipeline import Pipeline
from service.publisher import ConfigStore, SensorPublisher
from service.sources import SyntheticSource

from .conftest import Collector, release_stuck_subscriber, start_stuck_subscriber, wait_matching


@pytest.mark.skipif(not hasattr(signal, "SIGSTOP"), reason="needs SIGSTOP")
def test_frozen_subscriber_does_not_stall_the_pipeline(daemon_session, client_factory):
    session, ep = daemon_session
    healthy = Collector()
    client_factory(ep).declare_subscriber(
        "scanseg/front/*", zenoh.handlers.Callback(healthy.on_sample)
    )
    frozen = start_stuck_subscriber(ep)
    n = 3000  # 1081 beams at 1000 scans/s: about 4 MB/s of scans for 3 s
    source = SyntheticSource("office", rate_hz=1000, step_deg=0.25, count=n, cache=8)
    pub = SensorPublisher(session, "scanseg/front", ConfigStore({"name": "front"}))
    pipeline = Pipeline("front", lambda: source, pub, make_segmenter("split"), status_period=0.2)
    try:
        wait_matching(pub._lines)
        pipeline.start()
        assert frozen.stdout.readline().strip() == "ready"
        os.kill(frozen.pid, signal.SIGSTOP)
        frozen_at = pipeline._lines_out
        statuses = len(healthy.of("/status"))
        pipeline._threads[0].join(60)  # the acquisition ends when the source has sent n scans
        assert not pipeline.running
        assert pipeline.stop(timeout=1.5)  # no put is stuck behind the frozen subscriber
    finally:
        release_stuck_subscriber(frozen)
    st = pipeline.status()
    assert pipeline._scans_in == n  # the acquisition never waited
    assert st.scans_in == n and st.drops["segment_errors"] == 0
    assert pipeline._lines_out + st.drops["mailbox"] == n  # every scan published or counted
    assert pipeline._lines_out > frozen_at  # kept publishing while the subscriber was frozen
    assert healthy.wait_for(lambda c: len(c.of("/lines")) >= 0.9 * pipeline._lines_out, 10)
    assert len(healthy.of("/status")) > statuses  # status went on too
