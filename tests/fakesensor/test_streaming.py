"""Streaming and scan contents: counters, clocks, LMDscandatacfg, output range, ground truth."""

from __future__ import annotations

import itertools
import time

import numpy as np

from driver.cola import Dialect, Telegram, frame_b, request_event
from fakesensor.sources import SceneSource
from tests.fakesensor.clients import stx as _stx
from tests.fakesensor.conftest import RawClient

LOGIN = _stx("sMN SetAccessMode 03 F4724744")


def test_stream_timing_fields_and_start_status(fake_lms_factory):
    fs = fake_lms_factory(dialect="b", warmup=1.5, faults=["late-first-scan:seconds=0.078"])
    with RawClient(fs.ports[0]) as c:
        assert c.request(request_event("LMDscandata", True), Dialect.B).args == (1,)
        t_sea = time.monotonic()
        assert not fs.device.measuring  # subscribed during the warm-up
        scans = c.scans(10)
        t_first = time.monotonic()
    assert t_first - t_sea >= 0.07  # the fault: the first scan no earlier than 78 ms after sEA
    # subscribed during the warm-up: the stream starts with the measuring run, status 01 00 first
    assert [s.scan_counter for s in scans] == list(range(10))
    assert [s.device_status for s in scans] == [(1, 0)] * 7 + [(0, 0)] * 3
    assert [s.telegram_counter for s in scans] == list(range(10))
    for a, b in itertools.pairwise(scans):
        assert b.time_since_startup_us - a.time_since_startup_us == 20000
    for s in scans:
        assert 3100 <= s.time_of_transmission_us - s.time_since_startup_us <= 3300
        assert s.serial_number == fs.config.serial_number
        assert s.measurement_frequency == 360 and s.scan_frequency == 5000
        assert s.timestamp is None and s.channels8 == ()


def test_poll_without_login_and_stream_only_when_subscribed(fake_lms_factory):
    fs = fake_lms_factory(dialect="a")
    assert fs.wait_for(lambda: fs.stats().scans_produced > 2)
    with RawClient(fs.ports[0], timeout=0.3) as c:
        c.send(_stx("sRN LMDscandata"))
        polled = c.next_telegram()
        assert polled.command == "sRA LMDscandata"
        assert polled.args[0].channel("DIST1").values.shape == (541,)
        time.sleep(0.1)
        assert c.recv_or_nothing(0.1) == b""  # polled, never subscribed: no stream
        c.sock.settimeout(5.0)
        assert c.one_read(_stx("sEN LMDscandata 1")) == _stx("sEA LMDscandata 1")
        c.scans(3)
        c.send(_stx("sEN LMDscandata 0"))
        while True:  # scans already under way may still arrive before the sEA
            ev = c.next_telegram()
            if ev.kind == "sEA":
                assert ev.args == (0,)
                break
        assert c.recv_or_nothing(0.15) == b""


def test_stop_measuring_stops_the_stream(fake_lms_factory):
    fs = fake_lms_factory(dialect="a", spinup=0.1)
    assert fs.wait_for(lambda: fs.device.measuring)
    with RawClient(fs.ports[0], timeout=2.0) as c:
        c.one_read(LOGIN)
        assert c.one_read(_stx("sEN LMDscandata 1")) == _stx("sEA LMDscandata 1")
        c.scans(2)
        c.send(_stx("sMN LMCstopmeas"))
        while c.next_telegram().kind != "sAN":
            pass
        assert c.recv_or_nothing(0.15) == b""
        c.sock.settimeout(5.0)
        c.send(_stx("sMN LMCstartmeas"))
        scans = c.scans(2)  # still subscribed: the stream resumes after the spin-up
    assert scans[0].scan_counter < 3 and scans[0].device_status == (1, 0)


def test_scandatacfg_changes_the_scans(fake_lms_factory):
    fs = fake_lms_factory(dialect="a")
    assert fs.wait_for(lambda: fs.device.measuring)
    with RawClient(fs.ports[0]) as c:
        c.one_read(LOGIN)
        # remission on, 8-bit; time block on; output interval 2
        cfg = "sWN LMDscandatacfg 01 00 1 0 0 00 00 0 0 0 1 +2"
        assert c.one_read(_stx(cfg)) == _stx("sWA LMDscandatacfg")
        assert c.one_read(_stx("sRN LMDscandatacfg")) == _stx(
            "sRA LMDscandatacfg 1 0 1 0 0 0 0 0 0 0 1 2"
        )
        assert c.one_read(_stx("sEN LMDscandata 1")) == _stx("sEA LMDscandata 1")
        a = c.scans(3)
        assert c.one_read(_stx("sEN LMDscandata 0"))[:1] == b"\x02"
        # DIST1 + DIST2 (second echo), 16-bit RSSI, every scan, name and comment blocks
        cfg = "sWN LMDscandatacfg 03 00 1 1 0 00 00 0 1 1 0 +1"
        c.sock.settimeout(1.0)
        c.send(_stx(cfg))
        while c.next_telegram().kind != "sWA":
            pass
        c.send(_stx("sEN LMDscandata 1"))
        b = c.scans(3)
    assert all(s.channel("RSSI1").bits == 8 and s.channels8 for s in a)
    assert all(s.timestamp is not None and s.timestamp.year == 1970 for s in a)
    assert {y.scan_counter - x.scan_counter for x, y in itertools.pairwise(a)} == {2}
    for s in b:
        assert [ch.name for ch in s.channels16] == ["DIST1", "RSSI1", "DIST2", "RSSI2"]
        assert s.device_name == "not defined" and s.comment is not None
        assert not s.channel("DIST2").values.any()
        assert s.timestamp is None
    assert {y.scan_counter - x.scan_counter for x, y in itertools.pairwise(b)} == {1}


def test_synthetic_scans_follow_the_model_and_the_output_range(fake_lms_factory):
    src = SceneSource("corridor", seed=3)
    fs = fake_lms_factory(dialect="b", source=src)
    assert fs.wait_for(lambda: fs.device.measuring)
    with RawClient(fs.ports[0]) as c:
        scans = []
        c.send(bytes.fromhex("020202020000001173454e204c4d447363616e64617461200133"))
        scans = c.scans(3)
        # output range 0 .. 90 deg (device), written verbatim, applied on the 0.5 deg grid
        c.send(bytes.fromhex("0202020200000017734d4e205365744163636573734d6f64652003f4724744b3"))
        c.send(frame_b(b"sWN LMPoutputRange " + bytes.fromhex("00010000138800000003000dbba3")))
        got = []
        while len(got) < 3:
            ev = c.next_event()
            is_scan = isinstance(ev, Telegram) and ev.name == "LMDscandata"
            if is_scan and ev.args[0].channel("DIST1").values.shape[0] != 541:
                got.append(ev.args[0])
    for s in scans:
        truth = fs.truth(s.scan_counter)
        assert truth is not None
        dist = s.channel("DIST1")
        assert dist.start_angle == -450000 and dist.step == 5000
        # device angle = sensor angle + 90 deg
        np.testing.assert_allclose(np.degrees(truth.angles[0]) + 90.0, -45.0, atol=1e-9)
        expect = np.where(np.isfinite(truth.ranges), np.rint(truth.ranges * 1000.0), 0)
        np.testing.assert_array_equal(dist.values, expect.astype(np.uint16))
        ok = np.isfinite(truth.ranges) & ~truth.outlier & np.isfinite(truth.true_ranges)
        err = dist.values[ok] / 1000.0 - truth.true_ranges[ok]
        assert np.abs(err).max() < 0.1  # range noise only (sigma ~12 mm)
        assert not np.any(dist.values[~np.isfinite(truth.ranges)])  # no echo -> 0
    for s in got:
        dist = s.channel("DIST1")
        assert dist.start_angle == 0 and dist.values.shape == (181,)
        truth = fs.truth(s.scan_counter)
        expect = np.where(np.isfinite(truth.ranges), np.rint(truth.ranges * 1000.0), 0)
        np.testing.assert_array_equal(dist.values, expect[90:271].astype(np.uint16))
