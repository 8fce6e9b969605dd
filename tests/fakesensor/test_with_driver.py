"""Our own driver (driver.lms100) against the fake sensor over TCP: both dialects, polling, and
a reconnect after an injected disconnect."""

from __future__ import annotations

import math

import pytest

from driver.lms100 import DriverConfig, Lms100


def _take(sensor: Lms100, n: int) -> list:
    out = []
    for scan in sensor.scans():
        out.append(scan)
        if len(out) >= n:
            sensor.stop()
    return out


@pytest.mark.parametrize("dialect", ["a", "b"])
def test_driver_streams_in_the_device_dialect(fake_lms_factory, dialect):
    fs = fake_lms_factory(dialect=dialect)
    cfg = DriverConfig(url=f"tcp://127.0.0.1:{fs.ports[0]}", dialect="auto", step_deg=0.5)
    with Lms100.open(cfg) as sensor:
        scans = _take(sensor, 5)
        ident = sensor.identity
    assert ident is not None and ident.dialect == dialect.upper()
    assert ident.firmware.strip() == "V1.80.2"
    assert all(s.n_beams == 541 for s in scans)
    assert math.isclose(scans[0].angle_min, math.radians(-135.0), abs_tol=1e-9)
    truth = fs.truth(scans[-1].scan_counter)
    assert truth is not None  # the ground truth of what the driver got, by scan counter


def test_driver_reconnects_after_a_disconnect(fake_lms_factory):
    fs = fake_lms_factory(dialect="b", faults=["disconnect:after=10"])
    cfg = DriverConfig(
        url=f"tcp://127.0.0.1:{fs.ports[0]}", dialect="b", backoff_initial_s=0.05, step_deg=0.5
    )
    with Lms100.open(cfg) as sensor:
        scans = _take(sensor, 25)
        stats = sensor.stats
    assert stats.reconnects >= 1
    assert fs.faults.fired("disconnect") >= 1
    assert fs.stats().connections >= 2
    assert len(scans) >= 25


def test_driver_polls_like_sick_scan_tcp(fake_lms_factory):
    fs = fake_lms_factory(dialect="a")
    cfg = DriverConfig(url=f"tcp://127.0.0.1:{fs.ports[0]}", dialect="a", mode="poll")
    with Lms100.open(cfg) as sensor:
        scans = _take(sensor, 3)
    assert all(s.n_beams == 271 for s in scans)  # every second beam of 541 (step 1 deg)
