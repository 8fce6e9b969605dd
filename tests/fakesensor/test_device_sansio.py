"""The device model without sockets or sleeps: time is passed in, so phases are exact."""

from __future__ import annotations

import pytest

from driver.cola import Dialect, Telegram, request_event, request_method, request_read
from driver.errors import ConfigError
from fakesensor.device import Device, DeviceConfig
from fakesensor.faults import FaultPlan, parse_fault
from fakesensor.sources import SceneSource

SRC = SceneSource("office", seed=1)


def _device(**kw: object) -> Device:
    opts: dict = {"warmup_s": 3.0, "spinup_s": 1.0, "respin_s": 2.0, **kw}
    cfg = DeviceConfig(dialect=Dialect.B, **opts)
    return Device(cfg, SRC, now=100.0)


def _ask(dev: Device, session, tel: Telegram, now: float) -> Telegram:
    out = dev.handle(session, Telegram(tel.kind, tel.name, tel.args, Dialect.B), now)
    assert len(out) == 1
    return out[0].telegram


def test_boot_states_and_device_state():
    dev = _device()
    s = dev.open_session("t", 100.0)
    times = (0, 1.1, 2.1, 2.6, 2.95)
    stlms = [_ask(dev, s, request_read("STlms"), 100.0 + t).args[0] for t in times]
    assert stlms == [1, 2, 4, 5, 6]
    assert _ask(dev, s, request_read("SCdevicestate"), 101.0).args == (0,)  # busy booting
    assert _ask(dev, s, request_read("STlms"), 103.0).args[0] == 7
    assert _ask(dev, s, request_read("SCdevicestate"), 103.0).args == (1,)
    assert dev.measure_start == 103.0  # measuring began exactly when the warm-up ended
    login = request_method("SetAccessMode", 3, 0xF4724744)
    assert _ask(dev, s, login, 103.1).args == (1,)
    assert _ask(dev, s, request_read("SCdevicestate"), 103.2).args == (0,)  # logged in
    # a new frequency re-spins on Run: 0 until measuring again, then 1
    cfg = request_method("mLMPsetscancfg", 2500, 1, 5000, -450000, 2250000)
    assert _ask(dev, s, cfg, 103.3).args[0] == 0
    assert dev.frequency == 5000
    assert _ask(dev, s, request_method("Run"), 103.4).args == (1,)
    assert dev.frequency == 2500 and dev.phase == "spinup"
    assert _ask(dev, s, request_read("SCdevicestate"), 104.0).args == (0,)
    assert _ask(dev, s, request_read("SCdevicestate"), 105.4).args == (1,)


def test_scan_schedule_is_absolute():
    dev = _device(warmup_s=0.0, first_scan_delay_s=0.0)
    s = dev.open_session("t", 100.0)
    _ask(dev, s, request_event("LMDscandata", True), 100.0)
    tx = dev.config.tx_delay_us / 1e6
    due = [dev.next_scan_due()]
    scans = []
    for _ in range(6):
        # tick late by a varying amount: the schedule does not move
        result = dev.tick(due[-1] + 0.004)
        scans += [d.telegram.args[0] for d in result.deliveries]
        due.append(dev.next_scan_due())
    assert [round(d - 100.0 - tx, 9) for d in due[:4]] == [0.0, 0.02, 0.04, 0.06]
    assert [x.time_since_startup_us for x in scans[2:5]] == [40000, 60000, 80000]
    # far behind (a paused process): measured scans are skipped, not burst out
    before = dev.run_index
    result = dev.tick(due[-1] + 2.0)
    assert dev.run_index - before >= 100 and len(result.deliveries) <= 2


def test_device_faults_fire_on_device_scans():
    plan = FaultPlan([parse_fault("dialect:after=3,to=a"), parse_fault("restart:after=5,down=0.5")])
    dev = Device(DeviceConfig(dialect=Dialect.B, warmup_s=0.0), SRC, plan, now=0.0)
    r = dev.tick(0.0 + 3 * 0.02 + 0.01)
    assert dev.dialect is Dialect.A and r.restart is None
    r = dev.tick(0.2)
    assert r.restart == 0.5
    dev.reboot(1.0)
    assert dev.phase == "boot" and dev.telegram_counter == 0 and dev.restarts == 1
    dev.tick(1.0)
    assert dev.phase == "measuring"  # after its (zero) warm-up
    assert dev.dialect is Dialect.B  # back to what was saved


def test_wrong_dialect_is_ignored_unless_lenient():
    dev = _device()
    s = dev.open_session("t", 100.0)
    a_req = Telegram("sRN", "SCdevicestate", (), Dialect.A)
    assert dev.handle(s, a_req, 100.0) == []
    lenient = Device(DeviceConfig(dialect=Dialect.B, lenient=True), SRC, now=0.0)
    s2 = lenient.open_session("t", 0.0)
    out = lenient.handle(s2, a_req, 0.0)
    assert out[0].dialect is Dialect.A


def test_startmeas_while_measuring_starts_a_new_run():
    dev = _device(warmup_s=0.0, first_scan_delay_s=0.0)
    s = dev.open_session("t", 100.0)
    _ask(dev, s, request_method("SetAccessMode", 3, 0xF4724744), 100.0)
    _ask(dev, s, request_event("LMDscandata", True), 100.0)
    dev.tick(100.5)
    assert dev.run_index > 20
    assert _ask(dev, s, request_method("LMCstartmeas"), 100.51).args == (0,)
    assert dev.run_index == 0 and dev.measuring  # no spin-up, counters from 0
    scans = [d.telegram.args[0] for d in dev.tick(100.51 + 0.2).deliveries]
    assert [x.scan_counter for x in scans] == list(range(len(scans)))
    assert scans[0].device_status == (1, 0)


def _scan_starts(dev: Device, n: int) -> list[float]:
    """The start times (s) of the next ``n`` scans, ticked exactly at their deadlines."""
    tx = dev.config.tx_delay_us / 1e6
    starts = []
    while len(starts) < n:
        due = dev.next_scan_due()
        assert due is not None
        starts.append(round(due - tx, 9))
        dev.tick(due)
    return starts


def test_a_new_run_keeps_the_mirrors_revolutions():
    """LMCstartmeas on a spinning mirror restarts the counters, not the phase: the first scan of
    the new run starts at the next revolution of the old grid."""
    dev = _device(warmup_s=0.0)
    s = dev.open_session("t", 100.0)
    _ask(dev, s, request_method("SetAccessMode", 3, 0xF4724744), 100.0)
    _ask(dev, s, request_event("LMDscandata", True), 100.0)
    assert _scan_starts(dev, 3) == [100.0, 100.02, 100.04]
    _ask(dev, s, request_method("LMCstartmeas"), 100.0537)
    assert dev.run_index == 0
    assert _scan_starts(dev, 3) == [100.06, 100.08, 100.1]
    # stopped, the mirror's grid is gone: after the spin-up (1 s) a new one starts
    _ask(dev, s, request_method("LMCstopmeas"), 100.107)
    _ask(dev, s, request_method("LMCstartmeas"), 100.2)
    dev.tick(101.2)
    assert _scan_starts(dev, 2) == [101.2, 101.22]


def test_mirror_phase_puts_devices_in_phase():
    """Devices powered up apart scan out of phase; a fixed ``mirror_phase_s`` aligns them on the
    monotonic clock (s mod the period)."""
    late = Device(DeviceConfig(dialect=Dialect.B), SRC, now=100.007)
    late.tick(100.007)  # measuring from the (zero) warm-up's end
    assert _scan_starts(late, 2) == [100.007, 100.027]
    for now in (100.0, 100.007, 100.013):
        dev = Device(DeviceConfig(dialect=Dialect.B, mirror_phase_s=0.005), SRC, now=now)
        dev.tick(now)
        first = 100.005 if now <= 100.005 else 100.025
        assert _scan_starts(dev, 2) == [first, round(first + 0.02, 9)]
    with pytest.raises(ConfigError, match="mirror_phase_s"):
        DeviceConfig.from_options(mirror_phase_s=float("nan"))


def test_a_drifting_mirror_is_slower_by_its_ppm_and_stamps_true_times():
    dev = Device(DeviceConfig(dialect=Dialect.B, mirror_drift_ppm=1000.0), SRC, now=100.0)
    s = dev.open_session("t", 100.0)
    _ask(dev, s, request_event("LMDscandata", True), 100.0)
    assert _scan_starts(dev, 3) == [100.0, 100.02002, 100.04004]
    scans = [d.telegram.args[0] for d in dev.tick(100.5).deliveries]
    assert [x.time_since_startup_us for x in scans[:2]] == [60060, 80080]  # scans 3 and 4
    for bad in (60_000.0, float("nan")):
        with pytest.raises(ConfigError, match="mirror_drift_ppm"):
            DeviceConfig.from_options(mirror_drift_ppm=bad)


def _first_streamed_start(dev: Device, s, t_sen: float) -> float:
    """Subscribe at ``t_sen``; the start time (s) of the first scan streamed to ``s``."""
    _ask(dev, s, request_event("LMDscandata", True), t_sen)
    tx = dev.config.tx_delay_us / 1e6
    t = t_sen
    while True:
        t = dev.next_scan_due()
        if dev.tick(t).deliveries:
            return t - tx


def test_defaults_are_a_device_that_has_been_on():
    cfg = DeviceConfig(dialect=Dialect.B)
    assert (cfg.warmup_s, cfg.spinup_s, cfg.first_scan_delay_s) == (0.0, 0.0, 0.0)
    dev = Device(cfg, SRC, now=100.0)
    s = dev.open_session("t", 100.0)
    assert _ask(dev, s, request_read("STlms"), 100.0).args[0] == 7  # on as soon as it exists
    _ask(dev, s, request_method("SetAccessMode", 3, 0xF4724744), 100.001)
    _ask(dev, s, request_method("LMCstopmeas"), 100.002)
    _ask(dev, s, request_method("LMCstartmeas"), 100.003)
    assert _ask(dev, s, request_read("STlms"), 100.003).args[0] == 7  # no spin-up


def test_first_scan_after_sen_is_the_next_scan_of_the_run():
    dev = Device(DeviceConfig(dialect=Dialect.B), SRC, now=100.0)
    s = dev.open_session("t", 100.0)
    t_sen = 100.0 + 0.5 + 0.007  # 7 ms into a 20 ms scan period
    start = _first_streamed_start(dev, s, t_sen)
    assert t_sen <= start < t_sen + 0.02  # 3..24 ms after the sEA once sent (6.5 item 8)


def test_late_first_scan_fault_holds_the_stream_back():
    plan = FaultPlan([parse_fault("late-first-scan:seconds=0.078,count=1")])
    dev = Device(DeviceConfig(dialect=Dialect.B), SRC, plan, now=100.0)
    s = dev.open_session("t", 100.0)
    start = _first_streamed_start(dev, s, 100.5)
    assert 100.578 <= start < 100.598 and plan.fired("late-first-scan") == 1
    _ask(dev, s, request_event("LMDscandata", False), start + 0.05)
    again = _first_streamed_start(dev, s, start + 0.1)  # count=1: the next one is not held
    assert again < start + 0.1 + 0.02
