"""The STlms poll while streaming (DriverConfig.status_poll_s): asked without pausing the scans,
its answer caught between them, a device that leaves state 7 reported, silence harmless."""

from __future__ import annotations

import pytest

from driver.cola import Dialect, answer
from driver.errors import ConfigError
from driver.lms100 import STATUS_POLL_GIVE_UP, DriverConfig, Lms100
from driver.session import DeviceStatus
from tests.driver.test_lms100 import cfg, take
from tests.driver.test_session_device import ScriptedDevice


def stlms(state: int, temperature_flag: int = 0):
    return answer("sRA", "STlms", state, temperature_flag, "12:34:56", "01.02.2026", 0, 5, 0)


@pytest.mark.parametrize("dialect", [Dialect.A, Dialect.B])
def test_the_poll_reports_state_temperature_and_a_device_that_left_state_7(dialect):
    with ScriptedDevice(dialect=dialect) as dev:
        dev.fault("STlms", "answer", stlms(7), times=2)
        dev.fault("STlms", "answer", stlms(4, temperature_flag=1), skip=0)
        with Lms100.open(cfg(dev, status_poll_s=0.1)) as sensor:
            scans = take(sensor, 2000, until=lambda s: sensor.stats.stlms_answers >= 4)
            st = sensor.stats
    polls = [r for r in dev.requests if r.name == "STlms"]
    assert len(polls) >= 4 and st.stlms_answers >= 4 and st.stlms_unanswered == 0
    assert st.stlms_state == 4 and st.stlms_state_name == "rotated"
    assert st.stlms_temperature_ok is False and st.stlms_clock == "01.02.2026 12:34:56"
    assert st.stlms_not_measuring == st.stlms_answers - 2 and st.stlms_extra == (0, 5, 0)
    # the scans went on meanwhile: no gap, no timeout, no reconnect
    counters = [s.scan_counter for s in scans]
    assert counters == list(range(counters[0], counters[0] + len(counters)))
    assert st.timeouts == 0 and st.reconnects == 0 and st.lost_scans == 0


def test_an_unanswered_poll_is_harmless_and_given_up_after_a_few():
    with ScriptedDevice() as dev:
        dev.fault("STlms", "silent")
        with Lms100.open(cfg(dev, status_poll_s=0.1, request_timeout_s=0.1)) as sensor:
            scans = take(
                sensor, 5000, until=lambda s: sensor.stats.stlms_unanswered >= STATUS_POLL_GIVE_UP
            )
            more = take(sensor, 40)  # 0.8 s more: no further poll on this connection
            st = sensor.stats
    polls = [r for r in dev.requests if r.name == "STlms"]
    assert len(polls) == STATUS_POLL_GIVE_UP and st.stlms_polls == STATUS_POLL_GIVE_UP
    assert st.stlms_state is None and st.stlms_answers == 0
    assert st.timeouts == 0 and st.reconnects == 0 and len(scans) + len(more) > 40


def test_an_sfa_to_the_poll_is_counted_not_fatal():
    # the scripted device answers STlms with sFA 3
    with ScriptedDevice() as dev, Lms100.open(cfg(dev, status_poll_s=0.1)) as sensor:
        take(sensor, 2000, until=lambda s: sensor.stats.stlms_unanswered >= 2)
        st = sensor.stats
    assert st.stlms_state is None and st.reconnects == 0


def test_no_poll_unless_asked_and_bad_periods_are_config_errors():
    with ScriptedDevice() as dev, Lms100.open(cfg(dev)) as sensor:
        take(sensor, 30)
    assert not [r for r in dev.requests if r.name == "STlms"]
    for bad in (0.0, -1.0, float("nan")):
        with pytest.raises(ConfigError, match="status_poll_s"):
            DriverConfig(status_poll_s=bad)


def test_device_status_from_the_manual_example():
    st = DeviceStatus.from_answer(stlms(7))
    assert st.state == 7 and st.state_name == "ready for measurement" and st.temperature_ok
    assert st.extra == (0, 5, 0)
