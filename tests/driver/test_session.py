"""ColaChannel and Lms100Session against the scripted device over real loopback TCP."""

from __future__ import annotations

import logging
import threading

import pytest

from driver import errors
from driver.cola import Dialect, request_read
from driver.session import ColaChannel, Lms100Session, ScanDataConfig, password_hash
from driver.transport import make_transport
from tests.driver.test_session_device import ScriptedDevice

T = 0.3  # request timeout in these tests (the scripted device answers in well under 1 ms)


@pytest.fixture
def dev():
    with ScriptedDevice() as d:
        yield d


def open_session(dev: ScriptedDevice, dialect: Dialect = Dialect.A, **kw):
    transport = make_transport(dev.url, connect_timeout=2.0)
    transport.open()
    ch = ColaChannel(transport, dialect, request_timeout_s=T, **kw)
    return transport, ch, Lms100Session(ch)


@pytest.fixture
def session(dev):
    transport, _ch, s = open_session(dev)
    yield s
    transport.close()


def test_password_hashes_match_the_known_ones():
    assert password_hash("client") == 0xF4724744
    assert password_hash("main") == 0xB21ACE26
    assert password_hash("servicelevel") == 0x81BE23AA


@pytest.mark.parametrize("dialect", [Dialect.A, Dialect.B])
def test_probe_finds_the_dialect_either_order(dialect):
    with ScriptedDevice(dialect=dialect) as dev:
        transport, ch, s = open_session(dev)
        try:
            got, state = s.probe_dialect((Dialect.A, Dialect.B), T)
            assert got is dialect and state == 1
            assert ch.dialect is dialect
        finally:
            transport.close()


def test_probe_silence_in_both_dialects_times_out(dev):
    dev.fault("SCdevicestate", "silent")
    transport, ch, s = open_session(dev)
    try:
        with pytest.raises(errors.ColaTimeoutError, match="no SCdevicestate probe"):
            s.probe_dialect((Dialect.A, Dialect.B), 0.15)
        assert ch.stats.timeouts == 0  # probes are not counted as faults
    finally:
        transport.close()


def test_full_startup_order_never_polls_state_while_logged_in(dev, session):
    session.probe_dialect((Dialect.A,), T)
    session.login("client")
    assert session.read_scan_config().frequency == 5000
    assert session.read_output_range().degrees == (-45.0, 225.0)
    session.set_scan_data_config(ScanDataConfig(remission=True, time=True))
    got = session.ch.request(request_read("LMDscandatacfg")).args
    assert got == ScanDataConfig(remission=True, time=True).args()
    session.start_measurement()
    session.logout()
    assert session.wait_ready(2.0, poll_interval=0.01) >= 0
    cmds = dev.commands()
    login, run = cmds.index("sMN SetAccessMode"), cmds.index("sMN Run")
    assert "sRN SCdevicestate" not in cmds[login:run]
    assert cmds[run + 1] == "sRN SCdevicestate"


def test_wrong_password_is_access_denied(dev, session):
    with pytest.raises(errors.AccessDeniedError, match="wrong password"):
        session.login("not-the-password")
    session.login("client")  # the right one still works on the same connection


def test_sfa_becomes_sopas_error_naming_the_code(dev, session):
    dev.fault("FirmwareVersion", "sfa", 3)
    dev.fault("LMPscancfg", "sfa", 13)
    assert session.read_optional_text("FirmwareVersion") is None  # optional: tolerated
    with pytest.raises(errors.SopasError) as info:
        session.read_scan_config()
    assert info.value.code == 13 and info.value.name == "METHODIN_SERVER_BUSY"
    assert "sRN LMPscancfg" in str(info.value)


def test_sfa_to_login_with_access_code_is_access_denied(dev, session):
    dev.fault("SetAccessMode", "sfa", 1)
    with pytest.raises(errors.AccessDeniedError):
        session.login("client")


def test_invalid_scan_configuration_is_rejected_clearly(dev, session):
    session.login("client")
    with pytest.raises(
        errors.ConfigurationRejectedError, match=r"50 Hz at 0.25 deg.*frequency and res"
    ):
        session.set_scan_config(5000, 2500)
    cfg = session.set_scan_config(2500, 2500)
    assert (cfg.frequency, cfg.resolution) == (2500, 2500)


def test_silence_times_out_and_the_late_answer_is_dropped(dev, session, caplog):
    dev.fault("LMPscancfg", "delay", 0.5, times=1)
    with pytest.raises(errors.ColaTimeoutError, match="LMPscancfg"):
        session.read_scan_config()
    ch = session.ch
    assert ch.stats.timeouts == 1
    with caplog.at_level(logging.WARNING, logger="driver.session"):
        # the late sRA LMPscancfg arrives while this one waits: logged, dropped, not taken
        ans = ch.request(request_read("FirmwareVersion"), timeout=2.0)
    assert ans.name == "FirmwareVersion"
    assert ch.stats.late_answers == 1
    assert "dropped sRA LMPscancfg" in caplog.text


def test_mismatched_answer_is_dropped_and_the_right_one_taken(dev, session):
    dev.fault("LMPoutputRange", "stale")
    assert session.read_output_range().degrees == (-45.0, 225.0)
    assert session.ch.stats.late_answers == 1


def test_garbage_before_an_answer_is_counted_not_fatal(dev, session):
    dev.fault("LMPscancfg", "garbage")
    assert session.read_scan_config().resolution == 5000
    assert session.ch.stats.protocol_issues >= 1


def test_disconnect_in_the_middle_of_an_answer(dev, session):
    dev.fault("LMPscancfg", "half")
    with pytest.raises(errors.TransportClosedError):
        session.read_scan_config()
    with pytest.raises(errors.TransportClosedError):  # it stays closed
        session.read_output_range()


def test_wrong_dialect_is_silence(dev):
    transport, ch, _s = open_session(dev, Dialect.B)  # the device speaks A
    try:
        with pytest.raises(errors.ColaTimeoutError, match="CoLa-B"):
            ch.request(request_read("FirmwareVersion"), timeout=0.15)
    finally:
        transport.close()


def test_slow_answer_within_the_timeout_is_fine(dev, session):
    dev.fault("LMPscancfg", "delay", 0.1)
    assert session.read_scan_config().frequency == 5000


def test_one_request_outstanding():
    with ScriptedDevice() as dev:
        transport, ch, _ = open_session(dev)
        try:
            ch._outstanding = request_read("X")
            with pytest.raises(errors.LocalProtocolError):
                ch.request(request_read("FirmwareVersion"))
        finally:
            transport.close()


def test_wait_ready_logs_while_waiting_and_times_out(caplog):
    with ScriptedDevice(ready_delay_s=0.3, measuring=False) as dev:
        transport, _ch, s = open_session(dev)
        try:
            s.login("client")
            s.start_measurement()
            s.logout()
            with caplog.at_level(logging.INFO, logger="driver.session"):
                waited = s.wait_ready(5.0, poll_interval=0.05, log_every=0.1)
            assert 0.2 <= waited < 5.0
            assert "waiting for the sensor to be ready (SCdevicestate 0)" in caplog.text
            dev.model.ready_at = float("inf")
            with pytest.raises(errors.ColaTimeoutError, match=r"not ready after 0\.2 s"):
                s.wait_ready(0.2, poll_interval=0.05)
        finally:
            transport.close()


def test_wait_ready_error_state():
    with ScriptedDevice() as dev:
        dev.fault("SCdevicestate", "answer", None)
        from driver.cola import answer

        dev.faults["SCdevicestate"][0].value = answer("sRA", "SCdevicestate", 2)
        transport, _ch, s = open_session(dev)
        try:
            with pytest.raises(errors.DeviceError, match="SCdevicestate 2"):
                s.wait_ready(1.0, poll_interval=0.01)
        finally:
            transport.close()


def test_stop_event_cuts_a_wait_short():
    with ScriptedDevice() as dev:
        dev.fault("LMPscancfg", "silent")
        stop = threading.Event()
        transport, ch, _s = open_session(dev, stop_event=stop)
        try:
            threading.Timer(0.05, stop.set).start()
            with pytest.raises(errors.ColaTimeoutError, match="stopped"):
                ch.request(request_read("LMPscancfg"), timeout=5.0)
        finally:
            transport.close()


def test_switch_dialect_writes_eihstcola(dev, session):
    session.switch_dialect(Dialect.B, "client")
    assert dev.model.dialect is Dialect.B
    assert "sWN EIHstCola" in dev.commands()
