"""``scanseg serve`` compiles (or loads) the segmenter's kernel before the sensor is asked for
scans, so that no scan waits for it."""

from __future__ import annotations

import re

from .test_serve import start_serve, watch


def test_the_segmenter_is_ready_before_the_sensor_is_opened(
    procs, client_factory, fake_lms_factory
):
    fs = fake_lms_factory()
    p, ep = start_serve(procs, "--sensor", f"tcp://127.0.0.1:{fs.ports[0]}", "--name", "w")
    _, col = watch(client_factory, ep, "scanseg/w/*")
    assert col.wait_for(lambda c: len(c.of("w/lines")) >= 5, 30)
    p.terminate(timeout=2.0)
    _, err = p.close()
    ready = re.search(r"segmenter hybrid ready in (\d+\.\d+) s", err)
    assert ready, err
    assert ready.start() < err.index("connected to tcp")  # before the driver opens the sensor
