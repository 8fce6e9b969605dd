"""Lms100 against the team's fake sensor (fakesensor.server.FakeSensor) over real loopback TCP:
both dialects, every valid configuration, and its fault injection (``--fault`` specs)."""

from __future__ import annotations

import logging
import math
import time

import numpy as np
import pytest

from driver.errors import AccessDeniedError, ConfigurationRejectedError, SopasError
from driver.lms100 import DriverConfig, Lms100
from tests.driver.helpers import take as take_scans

fakesensor = pytest.importorskip("fakesensor.server")
FakeSensor = fakesensor.FakeSensor

FAST = {
    "request_timeout_s": 0.5,
    "ready_poll_s": 0.02,
    "backoff_initial_s": 0.02,
    "backoff_max_s": 0.2,
    "first_scan_timeout_s": 1.0,
}
QUICK = {"warmup": 0.02, "spinup": 0.05, "respin": 0.1}


def take(sensor: Lms100, n: int) -> list:
    """The first ``n`` scans, with a safety stop after 15 s (the fake sensor spins up)."""
    return take_scans(sensor, n, limit_s=15.0)


def url(fs) -> str:
    return f"tcp://{fs.host}:{fs.ports[0]}"


@pytest.mark.parametrize("dialect", ["a", "b"])
@pytest.mark.parametrize(("freq", "res"), [(25, 0.25), (25, 0.5), (50, 0.5)])
def test_streams_in_both_dialects_at_every_valid_configuration(dialect, freq, res):
    with FakeSensor(dialect=dialect, **QUICK) as fs:
        cfg = DriverConfig(
            url=url(fs), dialect=dialect, frequency_hz=freq, resolution_deg=res, **FAST
        )
        with Lms100.open(cfg) as sensor:
            assert sensor.identity.dialect == dialect.upper()
            assert sensor.identity.scan_frequency_hz == freq
            assert sensor.identity.resolution_deg == res
            scans = take(sensor, 3)
            st = sensor.stats
    assert len(scans) == 3 and st.reconnects == 0 and st.corrupt_telegrams == 0
    for s in scans:
        assert s.n_beams == 271
        assert s.angle_min == pytest.approx(math.radians(-135.0))
        assert s.scan_period == pytest.approx(1.0 / freq, rel=0.01)
        finite = s.ranges[np.isfinite(s.ranges)]
        assert finite.size > 100 and np.all((finite > 0) & (finite <= 20.0))
        assert s.serial_number == sensor.identity.serial_number


def test_native_resolution_and_rssi():
    with FakeSensor(dialect="b", **QUICK) as fs:
        cfg = DriverConfig(url=url(fs), step_deg=0.5, rssi=True, **FAST)
        with Lms100.open(cfg) as sensor:
            (s,) = take(sensor, 1)
    assert s.n_beams == 541 and s.intensities is not None and s.intensities.shape == (541,)


def test_invalid_configuration_is_rejected():
    with FakeSensor(**QUICK) as fs, pytest.raises(ConfigurationRejectedError):
        Lms100.open(DriverConfig(url=url(fs), frequency_hz=50, resolution_deg=0.25, **FAST))


def test_wrong_password():
    with FakeSensor(**QUICK) as fs, pytest.raises(AccessDeniedError):
        Lms100.open(DriverConfig(url=url(fs), password="wrong", **FAST))


def test_auto_dialect_and_switch():
    with FakeSensor(dialect="b", **QUICK) as fs:
        with Lms100.open(DriverConfig(url=url(fs), **FAST)) as sensor:
            assert sensor.identity.dialect == "B"
            take(sensor, 1)
        cfg = DriverConfig(url=url(fs), dialect="a", switch_dialect=True, **FAST)
        with Lms100.open(cfg) as sensor:
            assert sensor.identity.dialect == "A"
            assert len(take(sensor, 2)) == 2


def test_poll_mode():
    with (
        FakeSensor(dialect="a", **QUICK) as fs,
        Lms100.open(DriverConfig(url=url(fs), mode="poll", **FAST)) as sensor,
    ):
        scans = take(sensor, 3)
    assert len({s.scan_counter for s in scans}) == 3


@pytest.mark.parametrize(
    ("fault", "check"),
    [
        # an outage takes longer than a scan period (the new run's first scan comes >= 78 ms
        # after the subscription), so the scans due meanwhile are counted
        ("disconnect:after=5", lambda st: st.reconnects >= 1 and st.outage_scans >= 1),
        ("disconnect:after=5,rst", lambda st: st.reconnects >= 1 and st.outage_scans >= 1),
        (
            "stall:seconds=1.0,after=5",
            lambda st: st.reconnects >= 1 and st.timeouts >= 1 and st.outage_scans >= 10,
        ),
        ("garbage:every=3", lambda st: st.corrupt_telegrams >= 1 and st.reconnects == 0),
        ("corrupt-checksum:every=4", lambda st: st.corrupt_telegrams >= 1 and st.lost_scans >= 1),
        (
            "partial-writes:max=300",
            lambda st: st.corrupt_telegrams == 0 and st.reconnects == 0 and st.outage_scans == 0,
        ),
        ("sfa:command=LMCstartmeas,code=13,count=1", lambda st: st.sopas_errors == 1),
        ("drop:command=SetAccessMode,count=1", lambda st: st.timeouts == 1),
        ("restart:after=5,down=0.2", lambda st: st.reconnects >= 1),
    ],
)
@pytest.mark.parametrize("dialect", ["a", "b"])
def test_fault_is_survived(dialect, fault, check):
    with (
        FakeSensor(dialect=dialect, faults=[fault], **QUICK) as fs,
        Lms100.open(DriverConfig(url=url(fs), dialect=dialect, **FAST)) as sensor,
    ):
        scans = take(sensor, 12)
        st = sensor.stats
    assert len(scans) == 12, st
    assert check(st), st


@pytest.mark.parametrize("dialect", ["a", "b"])
def test_device_status_bits_reach_the_scans_and_the_stats(dialect, caplog):
    # the device's scans from 41 to 60 carry a contamination warning, then it clears
    faults = ["status:code=2,after=40,scans=20"]
    with (
        caplog.at_level(logging.INFO, logger="driver.lms100"),
        FakeSensor(dialect=dialect, faults=faults, **QUICK) as fs,
        Lms100.open(DriverConfig(url=url(fs), dialect=dialect, step_deg=0.5, **FAST)) as sensor,
    ):
        got = []
        for scan in take(sensor, 200):
            got.append(scan.device_status)
            if len(got) > 20 and got[-1] == (0, 0) and (2, 0) in got:
                break
        st = sensor.stats
    assert got.count((2, 0)) == 20, got
    assert (st.device_status, st.device_flags, st.device_health) == ((0, 0), (), "ok")
    assert (st.contamination_warning_scans, st.device_error_scans) == (20, 0)
    text = [r.getMessage() for r in caplog.records if "device" in r.getMessage()]
    assert any("contamination_warning (status 02 00)" in t for t in text), text
    assert "device status ok again" in text


@pytest.mark.parametrize("mode", ["stream", "poll"])
def test_a_driver_held_off_the_cpu_past_the_watchdog_is_not_a_silent_sensor(mode):
    # the thread that iterates the scans stalls for 1.2 s (longer than the 0.5 s watchdog)
    # while the sensor goes on measuring: streamed scans wait in the socket and are read, a poll
    # gets the newest scan; either way no reconnect, and no streamed scan is lost
    with (
        FakeSensor(dialect="b", **QUICK) as fs,
        Lms100.open(url(fs), dialect="b", watchdog_periods=5, mode=mode, **FAST) as sensor,
    ):
        scans = []
        for scan in sensor.scans():
            scans.append(scan)
            if len(scans) == 40:
                time.sleep(1.2)
            if len(scans) == 120:
                break
        st = sensor.stats
    assert (st.reconnects, st.timeouts, st.lost_scans) == (0, 0, 0), st
    counters = [s.scan_counter for s in scans]
    if mode == "stream":
        assert counters == list(range(counters[0], counters[0] + 120))  # none lost in the stall
    else:
        assert counters == sorted(set(counters))  # a new scan each poll, the stall skipped


def test_sfa_without_reconnect_raises():
    with (
        FakeSensor(faults=["sfa:command=LMPscancfg,code=13"], **QUICK) as fs,
        pytest.raises(SopasError, match="METHODIN_SERVER_BUSY"),
    ):
        Lms100.open(DriverConfig(url=url(fs), reconnect=False, **FAST))


def test_refused_then_served():
    with (
        FakeSensor(faults=["refuse:seconds=0.4"], **QUICK) as fs,
        Lms100.open(DriverConfig(url=url(fs), **FAST)) as sensor,
    ):
        scans = take(sensor, 2)
        st = sensor.stats
    assert len(scans) == 2 and st.reconnects >= 1


def test_clean_stop_with_stopmeas():
    with FakeSensor(**QUICK) as fs:
        cfg = DriverConfig(url=url(fs), stop_measurement=True, **FAST)
        with Lms100.open(cfg) as sensor:
            take(sensor, 2)
        assert fs.wait_for(lambda: fs.stats().clients == 0, 5.0)
        assert not fs.device.measuring


def test_auto_dialect_probes_the_dialect_last_seen_first_on_reconnect(caplog):
    # a CoLa-B device on a port other than 2112: auto probes CoLa-A first (unanswered, one
    # request timeout), then B; after a drop the driver asks in CoLa-B at once
    caplog.set_level("INFO", logger="driver")
    with (
        FakeSensor(dialect="b", faults=["disconnect:after=3"], **QUICK) as fs,
        Lms100.open(DriverConfig(url=url(fs), **FAST)) as sensor,
    ):
        scans = take(sensor, 8)
        st = sensor.stats
    assert len(scans) == 8 and st.reconnects >= 1
    unanswered = [r for r in caplog.records if "no answer to the CoLa-A probe" in r.getMessage()]
    answered = [r for r in caplog.records if "sensor speaks CoLa-B" in r.getMessage()]
    assert len(unanswered) == 1 and len(answered) == 1 + st.reconnects
