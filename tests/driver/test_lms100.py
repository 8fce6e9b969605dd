"""Lms100 end to end against the scripted device over real loopback TCP: start-up in both dialects
and every valid configuration, scans in SI units, every fault path, reconnect, clean stop."""

from __future__ import annotations

import itertools
import math
import random
import threading
import time

import numpy as np
import pytest

from driver.cola import Dialect
from driver.errors import (
    AccessDeniedError,
    ColaTimeoutError,
    ConfigError,
    ConfigurationRejectedError,
    SopasError,
    TransportError,
)
from driver.lms100 import Backoff, DialectMismatchError, DriverConfig, DriverStats, Lms100
from tests.driver.helpers import take
from tests.driver.test_session_device import ScriptedDevice

FAST = {
    "request_timeout_s": 0.3,
    "ready_poll_s": 0.02,
    "backoff_initial_s": 0.02,
    "backoff_max_s": 0.1,
    "first_scan_timeout_s": 0.5,
}


def cfg(dev: ScriptedDevice, **kw) -> DriverConfig:
    return DriverConfig(url=dev.url, **{**FAST, **kw})


def stream(dev: ScriptedDevice, n: int, **kw) -> tuple[list, DriverStats]:
    """The first ``n`` scans of an Lms100 on ``dev`` (``FAST`` + ``kw``), and its stats then."""
    with Lms100.open(cfg(dev, **kw)) as sensor:
        return take(sensor, n), sensor.stats


# --- start-up in both dialects and every valid configuration ------------------------------------


@pytest.mark.parametrize("dialect", [Dialect.A, Dialect.B])
@pytest.mark.parametrize(("freq", "res"), [(25, 0.25), (25, 0.5), (50, 0.5)])
def test_every_valid_configuration_streams_in_both_dialects(dialect, freq, res):
    with ScriptedDevice(dialect=dialect) as dev:
        with Lms100.open(cfg(dev, frequency_hz=freq, resolution_deg=res)) as sensor:
            ident = sensor.identity
            assert ident is not None and ident.dialect == dialect.value
            assert (ident.scan_frequency_hz, ident.resolution_deg) == (freq, res)
            assert ident.device_name == "LMS10x_FieldEval" and ident.firmware == "V1.80.2"
            scans = take(sensor, 3)
            assert sensor.stats.state == "streaming"
            assert sensor.identity.serial_number == 18090362
        assert len(scans) == 3
        written = [(freq * 100, round(res * 10000))] if (freq, res) != (50, 0.5) else []
        assert dev.config_writes == written  # mLMPsetscancfg only when different
        for s in scans:
            assert s.n_beams == 271  # default 1 deg step
            assert s.angle_min == pytest.approx(math.radians(-135.0))
            assert s.angle_increment == pytest.approx(math.radians(1.0))
            assert s.angle_max == pytest.approx(math.radians(135.0))
            assert s.scan_period == pytest.approx(1.0 / freq, rel=1e-3)
            assert s.time_increment == pytest.approx(1.0 / freq * 1.0 / 360.0, rel=1e-3)
        cmds = dev.commands()
        assert cmds[-1] == "sEN LMDscandata"  # the clean stop
        assert dev.requests[-1].args == (0,)


@pytest.mark.parametrize(("res", "step", "beams"), [(0.5, 0.5, 541), (0.25, 0.25, 1081)])
def test_native_step_and_si_units(res, step, beams):
    freq = 25 if res == 0.25 else 50
    with ScriptedDevice(frequency=freq * 100, resolution=round(res * 10000)) as dev:
        with Lms100.open(cfg(dev, step_deg=step)) as sensor:
            (s,) = take(sensor, 1)
        assert dev.config_writes == []  # nothing asked: nothing written
    assert s.n_beams == beams
    assert s.ranges.dtype == np.float32 and not s.ranges.flags.writeable
    idx = np.arange(beams)
    raw = 1000 + (idx * 7) % 3000
    expected = np.where(idx % 50 == 0, np.nan, raw / 1000.0)
    np.testing.assert_allclose(s.ranges, expected.astype(np.float32), rtol=1e-6)
    assert np.isnan(s.ranges[0]) and np.isnan(s.ranges).sum() == len(range(0, beams, 50))
    assert s.angle_increment == pytest.approx(math.radians(res))
    assert s.time_increment == pytest.approx(1.0 / freq * res / 360.0, rel=1e-3)
    assert s.intensities is None
    assert s.scan_time < s.stamp  # the first beam came before the telegram
    assert s.stamp - s.scan_time < 0.5
    assert s.device_time_us > 0 and s.telegram_counter > 0


def test_step_finer_than_the_scan_is_a_config_error():
    with ScriptedDevice() as dev, pytest.raises(ConfigError, match=r"step 0\.25"):
        Lms100.open(cfg(dev, step_deg=0.25))


@pytest.mark.parametrize("bits16", [False, True])
def test_rssi_8_and_16_bit(bits16):
    with ScriptedDevice() as dev:
        with Lms100.open(cfg(dev, rssi=True, rssi_16bit=bits16, step_deg=0.5)) as sensor:
            (s,) = take(sensor, 1)
        assert dev.model.datacfg[2:4] == (1, int(bits16))
    assert s.intensities is not None and s.intensities.dtype == np.float32
    np.testing.assert_array_equal(s.intensities, (np.arange(541) % 200).astype(np.float32))


def test_output_range_is_written():
    with (
        ScriptedDevice() as dev,
        Lms100.open(cfg(dev, output_range_deg=(0.0, 180.0), step_deg=0.5)) as sensor,
    ):
        assert sensor.identity.output_range_deg == (0.0, 180.0)
        (s,) = take(sensor, 1)
    assert s.n_beams == 361
    assert s.angle_min == pytest.approx(math.radians(-90.0))


def test_save_and_stop_measurement_only_when_asked():
    with ScriptedDevice() as dev:
        with Lms100.open(cfg(dev)) as sensor:
            take(sensor, 1)
        assert not dev.model.saved and dev.model.stopped_meas == 0
        assert "sMN mEEwriteall" not in dev.commands()
        with Lms100.open(cfg(dev, save_config=True, stop_measurement=True)) as sensor:
            take(sensor, 1)
        assert dev.model.saved and dev.model.stopped_meas == 1
        assert dev.commands()[-2:] == ["sMN SetAccessMode", "sMN LMCstopmeas"]


# --- dialects --------------------------------------------------------------------------------


def test_auto_dialect_falls_back():
    # tcp port != 2112: probes A first
    with ScriptedDevice(dialect=Dialect.B) as dev, Lms100.open(cfg(dev)) as sensor:
        assert sensor.identity.dialect == "B"
        take(sensor, 1)


def test_wrong_dialect_without_switch_is_a_clear_error():
    with (
        ScriptedDevice(dialect=Dialect.B) as dev,
        pytest.raises(DialectMismatchError, match="CoLa-B, not CoLa-A"),
    ):
        Lms100.open(cfg(dev, dialect="a"))


def test_dialect_switch_when_asked():
    with ScriptedDevice(dialect=Dialect.B) as dev:
        with Lms100.open(cfg(dev, dialect="a", switch_dialect=True)) as sensor:
            assert sensor.identity.dialect == "A"
            take(sensor, 1)
        assert dev.model.dialect is Dialect.A
        assert dev.connections == 2  # switched, then reconnected


# --- refusals that no retry can cure -------------------------------------------------------


def test_wrong_password_raises_even_with_reconnect():
    with ScriptedDevice(password="secret") as dev:
        with pytest.raises(AccessDeniedError):
            Lms100.open(cfg(dev, reconnect=True))
        assert dev.connections == 1


def test_invalid_configuration_raises():
    with (
        ScriptedDevice() as dev,
        pytest.raises(ConfigurationRejectedError, match=r"50 Hz at 0\.25 deg"),
    ):
        Lms100.open(cfg(dev, frequency_hz=50, resolution_deg=0.25))


def test_bad_settings_are_config_errors():
    for bad in (
        {"frequency_hz": 30},
        {"resolution_deg": 1.0},
        {"step_deg": 0.3},
        {"dialect": "c"},
        {"mode": "push"},
        {"output_range_deg": (10, 0)},
        {"url": "udp://x"},
        {"request_timeout_s": 0},
    ):
        with pytest.raises(ConfigError):
            DriverConfig(**bad)
    assert "secret" not in repr(DriverConfig(password="secret"))


# --- sFA, silence and slowness at each step ------------------------------------------------

STEPS = [
    "SetAccessMode",
    "LMPscancfg",
    "sRN LMPoutputRange",
    "sWN LMDscandatacfg",
    "LMCstartmeas",
    "Run",
    "sEN LMDscandata",
]


@pytest.mark.parametrize("step", STEPS)
def test_sfa_at_each_step_without_reconnect_raises(step):
    with ScriptedDevice() as dev:
        dev.fault(step, "sfa", 13)
        with pytest.raises(SopasError) as info:
            Lms100.open(cfg(dev, reconnect=False))
        assert "13" in str(info.value) and "METHODIN_SERVER_BUSY" in str(info.value)


@pytest.mark.parametrize("step", [*STEPS, "SCdevicestate"])
def test_sfa_once_at_each_step_is_survived_by_reconnecting(step):
    with ScriptedDevice() as dev:
        skip = 1 if step == "SCdevicestate" else 0  # the probe's sFA still tells the dialect
        dev.fault(step, "sfa", 13, times=1, skip=skip)
        scans, st = stream(dev, 2)
        assert len(scans) == 2
        assert st.reconnects == 1 and st.sopas_errors == 1
        assert "METHODIN_SERVER_BUSY" in st.last_error


def test_optional_identity_sfa_is_tolerated():
    with ScriptedDevice() as dev:
        dev.fault("DeviceIdent", "sfa", 2)
        dev.fault("FirmwareVersion", "sfa", 3)
        with Lms100.open(cfg(dev, reconnect=False)) as sensor:
            assert sensor.identity.device_name is None and sensor.identity.firmware is None
            assert len(take(sensor, 1)) == 1


@pytest.mark.parametrize("step", ["SCdevicestate", "SetAccessMode", "LMPscancfg", "Run"])
def test_silence_at_a_step_times_out(step):
    with ScriptedDevice() as dev:
        dev.fault(step, "silent")
        with pytest.raises(ColaTimeoutError):
            Lms100.open(cfg(dev, reconnect=False))


def test_slow_answers_are_fine():
    with ScriptedDevice() as dev:
        for name in ("SetAccessMode", "LMPscancfg", "LMCstartmeas", "sEN LMDscandata"):
            dev.fault(name, "delay", 0.1)
        with Lms100.open(cfg(dev, reconnect=False)) as sensor:
            assert len(take(sensor, 2)) == 2
            assert sensor.stats.timeouts == 0


def test_ready_wait_and_timeout():
    with (
        ScriptedDevice(measuring=False, ready_delay_s=0.2) as dev,
        Lms100.open(cfg(dev, reconnect=False)) as sensor,
    ):
        assert len(take(sensor, 1)) == 1
    with ScriptedDevice(measuring=False, ready_delay_s=60) as dev:
        t0 = time.monotonic()
        with pytest.raises(ColaTimeoutError, match="not ready"):
            Lms100.open(cfg(dev, reconnect=False, ready_timeout_s=0.3))
        assert time.monotonic() - t0 < 5


def test_disconnect_in_the_middle_of_an_answer_reconnects():
    with ScriptedDevice() as dev:
        dev.fault("LMPoutputRange", "half", times=1)
        with Lms100.open(cfg(dev)) as sensor:
            assert len(take(sensor, 1)) == 1
            assert sensor.stats.reconnects == 1
            assert "closed" in sensor.stats.last_error


# --- streaming faults ------------------------------------------------------------------------


def test_watchdog_reconnects_after_silence():
    with ScriptedDevice() as dev:
        dev.silence_after, dev.silence_count = 3, 50  # 1 s of no scans at 50 Hz
        scans, st = stream(dev, 6, watchdog_periods=5)
        assert len(scans) == 6
        assert st.reconnects == 1 and st.timeouts >= 1
        assert "watchdog" in st.last_error
        assert dev.connections == 2


def test_lost_scans_are_counted():
    with ScriptedDevice() as dev:
        dev.silence_after, dev.silence_count = 3, 3  # 60 ms: under the watchdog
        _, st = stream(dev, 6, watchdog_periods=10)
        assert st.lost_scans == 3 and st.reconnects == 0


def test_disconnect_in_the_middle_of_a_scan_reconnects():
    with ScriptedDevice() as dev:
        dev.cut_scan_after = 3
        scans, st = stream(dev, 5)
        assert len(scans) == 5 and st.reconnects == 1
        assert [s.seq for s in scans] == list(range(5))


@pytest.mark.parametrize("dialect", [Dialect.A, Dialect.B])
def test_corrupt_scans_are_counted_and_skipped(dialect):
    with ScriptedDevice(dialect=dialect) as dev:
        dev.corrupt_every = 4
        scans, st = stream(dev, 8, watchdog_periods=10)
        assert len(scans) == 8
        assert st.corrupt_telegrams >= 2 and st.lost_scans >= 2 and st.reconnects == 0


def test_device_restart_with_disconnect():
    with ScriptedDevice() as dev:
        dev.restart_after = 5
        with Lms100.open(cfg(dev)) as sensor:
            scans = take(sensor, 9)
            st = sensor.stats
            resets = sensor.clock_jitter().resets
        assert st.reconnects == 1 and dev.model.restarts == 1
        after = scans[4:]
        assert after[0].scan_counter < scans[3].scan_counter  # counters started over
        assert resets == 1  # the device clock went back: the clock filter restarted
        assert all(abs(s.stamp - s.scan_time) < 0.5 for s in scans)


def test_device_restart_without_disconnect():
    with ScriptedDevice() as dev:
        dev.restart_after, dev.restart_drops = 5, False
        with Lms100.open(cfg(dev)) as sensor:
            scans = take(sensor, 9)
            st = sensor.stats
            resets = sensor.clock_jitter().resets
        assert st.device_restarts == 1 and st.reconnects == 0 and st.lost_scans == 0
        assert resets == 1
        assert all(abs(s.stamp - s.scan_time) < 0.5 for s in scans)


def test_reconnect_with_backoff_while_refused():
    with ScriptedDevice() as dev:
        dev.refuse = True
        sensor = Lms100.open(cfg(dev, connect_timeout_s=0.5))
        try:
            assert sensor.stats.state == "backoff" and sensor.identity is None
            threading.Timer(0.3, setattr, (dev, "refuse", False)).start()
            scans = take(sensor, 2)
            st = sensor.stats
            assert len(scans) == 2 and st.reconnects >= 2 and st.state == "streaming"
        finally:
            sensor.close()
        assert sensor.stats.state == "stopped"


def test_no_reconnect_raises_the_first_failure():
    s = ScriptedDevice()
    url = s.url
    s.listener.close()  # nothing listens
    with pytest.raises(TransportError):
        Lms100.open(DriverConfig(url=url, reconnect=False, **FAST))


def test_max_attempts_gives_up():
    with ScriptedDevice() as dev:
        dev.fault("SCdevicestate", "silent")
        sensor = Lms100.open(cfg(dev, max_attempts=2, request_timeout_s=0.05))
        with pytest.raises(ColaTimeoutError):
            take(sensor, 1)
        sensor.close()
        assert dev.connections == 2


def test_backoff_is_bounded_jittered_exponential():
    b = Backoff(0.1, 1.0, random.Random(3))
    delays = [b.next_delay() for _ in range(8)]
    for n, d in enumerate(delays):
        base = min(1.0, 0.1 * 2**n)
        assert 0.5 * base <= d <= base
    assert len(set(delays)) == len(delays)  # jittered
    b.reset()
    assert b.next_delay() <= 0.1


# --- stop, callback, poll ------------------------------------------------------------------


def test_stop_from_another_thread_ends_scans_cleanly():
    with ScriptedDevice() as dev:
        sensor = Lms100.open(cfg(dev))
        got = []
        th = threading.Thread(target=lambda: got.extend(sensor.scans()))
        th.start()
        time.sleep(0.2)
        sensor.stop()
        th.join(5)
        assert not th.is_alive() and len(got) >= 2
        assert sensor.stats.state == "stopped"
        sensor.close()
        assert dev.requests[-1].command == "sEN LMDscandata" and dev.requests[-1].args == (0,)


def test_callback_form():
    with ScriptedDevice() as dev, Lms100.open(cfg(dev)) as sensor:
        seen = []

        def on_scan(scan):
            seen.append(scan.seq)
            if len(seen) == 3:
                sensor.stop()

        sensor.run(on_scan)
        assert seen == [0, 1, 2]


def test_poll_mode():
    with ScriptedDevice() as dev:
        with Lms100.open(cfg(dev, mode="poll")) as sensor:
            scans = take(sensor, 3)
        counters = [s.scan_counter for s in scans]
        assert len(set(counters)) == 3  # duplicates are not yielded
        cmds = dev.commands()
        assert "sEN LMDscandata" not in cmds and cmds.count("sRN LMDscandata") >= 3


def test_events_interleaved_with_answers():
    with ScriptedDevice(answer_with_event=True) as dev:
        dev.fault("sEN LMDscandata", "delay", 0.05)
        with Lms100.open(cfg(dev)) as sensor:
            assert len(take(sensor, 3)) == 3
            assert sensor.stats.late_answers == 0


def test_clock_estimate_is_stable():
    with ScriptedDevice() as dev, Lms100.open(cfg(dev)) as sensor:
        scans = take(sensor, 110)
        jitter = sensor.clock_jitter()
    periods = np.diff([s.scan_time for s in scans[100:]])
    assert np.all(np.abs(periods - 0.02) < 0.002)  # device period +-170 us, host jitter removed
    assert 5 <= jitter.samples <= 11  # counted once the filter settled (100 scans)


# --- serial ----------------------------------------------------------------------------------


class PtyBridge:
    """A real pty whose other end is relayed to a TCP server: a serial line to the device."""

    def __init__(self, tcp_port: int) -> None:
        import os
        import socket

        self.master, self.slave = os.openpty()
        self.name = os.ttyname(self.slave)
        self.sock = socket.create_connection(("127.0.0.1", tcp_port))
        self.stop = threading.Event()
        self.threads = [
            threading.Thread(target=self._up, daemon=True),
            threading.Thread(target=self._down, daemon=True),
        ]
        for th in self.threads:
            th.start()

    def _up(self) -> None:  # pty -> device
        import os
        import select

        while not self.stop.is_set():
            r, _, _ = select.select([self.master], [], [], 0.05)
            if r:
                try:
                    data = os.read(self.master, 65536)
                except OSError:
                    return
                if data:
                    self.sock.sendall(data)

    def _down(self) -> None:  # device -> pty
        import os

        self.sock.settimeout(0.05)
        while not self.stop.is_set():
            try:
                data = self.sock.recv(65536)
            except TimeoutError:
                continue
            except OSError:
                return
            if not data:
                return
            os.write(self.master, data)

    def close(self) -> None:
        import os

        self.stop.set()
        for th in self.threads:
            th.join(5)
        self.sock.close()
        os.close(self.master)
        os.close(self.slave)


def test_serial_line_gets_a_fitting_output_interval(caplog):
    import logging

    with ScriptedDevice(dialect=Dialect.B) as dev:
        bridge = PtyBridge(dev.port)
        try:
            url = f"serial://{bridge.name}?baudrate=460800"
            with (
                caplog.at_level(logging.INFO, logger="driver.lms100"),
                Lms100.open(DriverConfig(url=url, **FAST)) as sensor,
            ):
                assert sensor.identity.output_interval == 2
                scans = take(sensor, 3)
                st = sensor.stats
            assert dev.model.datacfg[11] == 2
            assert "serial link at 460800 bit/s" in caplog.text
            counters = [s.scan_counter for s in scans]
            assert all(b - a == 2 for a, b in itertools.pairwise(counters))
            assert st.lost_scans == 0
        finally:
            bridge.close()


def test_stop_during_a_long_start_up():
    with ScriptedDevice(measuring=False, ready_delay_s=60) as dev:
        sensor = Lms100(cfg(dev, ready_timeout_s=30))
        threading.Timer(0.3, sensor.stop).start()
        t0 = time.monotonic()
        sensor.connect()  # waits for SCdevicestate 1 until stopped
        assert time.monotonic() - t0 < 3
        assert list(sensor.scans()) == []
        sensor.close()
        assert sensor.stats.state == "stopped"


def test_fatal_error_in_scans_leaves_state_stopped():
    with ScriptedDevice(password="secret") as dev:
        sensor = Lms100(cfg(dev))
        with pytest.raises(AccessDeniedError):
            sensor.connect()
        assert sensor.stats.state == "stopped" and "AccessDenied" in sensor.stats.last_error
