"""driver.prewarm: the scan phase it tracks, the warm-up it runs, and the driver using it against
the fake sensor over real loopback TCP (no scan lost or changed, warm-ups counted)."""

from __future__ import annotations

import time

import numpy as np
import pytest

from driver.cola import ColaConnection, Dialect, Role, answer
from driver.cola.scandata import example_scan
from driver.errors import ConfigError
from driver.lms100 import DriverConfig, Lms100
from driver.prewarm import GUARD_S, WARM_BEAMS, Prewarm, warm_frame
from tests.driver.helpers import take

P = 0.02  # s, 50 Hz
LEAD = 0.0005


@pytest.fixture
def frame() -> tuple:
    """``(telegram, dialect)`` of a scan, as the driver hands it to :meth:`Prewarm.arrived`."""
    values = np.arange(541, dtype=np.uint16) + 1000
    return answer("sSN", "LMDscandata", example_scan(values)), Dialect.A


def test_nothing_is_due_before_the_first_scan(frame):
    warm = Prewarm(LEAD, P)
    assert warm.due() is None
    warm.arrived(10.0, *frame)
    assert warm.due() == pytest.approx(10.0 + P - LEAD)


def test_the_phase_follows_early_scans_at_once_and_late_ones_by_a_tenth(frame):
    warm = Prewarm(LEAD, P)
    warm.arrived(10.0, *frame)
    warm.arrived(10.0 + P - 0.001, *frame)  # 1 ms early: the phase is that scan
    assert warm.due() == pytest.approx(10.0 + 2 * P - 0.001 - LEAD)
    t = 10.0 + 2 * P - 0.001  # when the next scan is expected
    warm.arrived(t + 0.002, *frame)  # 2 ms late: one tenth of it
    assert warm.due() == pytest.approx(t + 0.0002 + P - LEAD)
    warm.arrived(t + 5 * P, *frame)  # a gap of more than a period: start again from it
    assert warm.due() == pytest.approx(t + 6 * P - LEAD)


def test_a_warm_up_decodes_the_kept_telegram_once_per_scan(frame):
    warm = Prewarm(LEAD, P)
    warm.arrived(10.0, *frame)
    seen = []
    warm.run(10.0 + P - LEAD, seen.append)
    assert warm.runs == 1 and warm.due() is None  # done until the next scan
    assert len(seen) == 1 and seen[0].channel("DIST1").values[0] == 1000
    warm.arrived(10.0 + P, *frame)  # the frame is kept
    assert warm.missed == 0 and warm.due() is not None
    warm.arrived(10.0 + 2 * P, *frame)  # this one came before its warm-up
    assert warm.missed == 1


def test_a_warm_up_too_near_its_scan_is_not_run_and_counts_as_missed(frame):
    # a thread that woke late would still be warming up when the scan comes, and delay it
    warm = Prewarm(LEAD, P)
    warm.arrived(10.0, *frame)
    seen = []
    warm.run(10.0 + P - GUARD_S / 2, seen.append)
    assert seen == [] and warm.runs == 0 and warm.missed == 1 and warm.due() is None
    warm.arrived(10.0 + P, *frame)  # the scan: not counted a second time
    assert warm.missed == 1
    warm.run(10.0 + 2 * P - GUARD_S * 2, seen.append)  # in time again
    assert len(seen) == 1 and warm.runs == 1


def test_the_warm_up_copy_is_the_scan_cut_short():
    values = np.arange(541, dtype=np.uint16) + 1000
    tel = answer("sSN", "LMDscandata", example_scan(values))
    for dialect in Dialect:
        conn = ColaConnection(Role.CLIENT)
        conn.receive_data(warm_frame(tel, dialect))
        short = conn.next_event().args[0]
        dist = short.channel("DIST1")
        assert list(dist.values) == list(values[:WARM_BEAMS])
        assert (dist.start_angle, dist.step) == (tel.args[0].channel("DIST1").start_angle, 5000)
        assert short.scan_counter == tel.args[0].scan_counter


def test_restart_forgets_the_connection_and_a_lead_of_a_period_is_off(frame):
    warm = Prewarm(LEAD, P)
    warm.arrived(10.0, *frame)
    warm.restart(0.04)
    assert warm.due() is None and not warm.off
    warm.restart(LEAD)
    warm.arrived(11.0, *frame)
    assert warm.off and warm.due() is None


@pytest.mark.parametrize("lead", [-0.001, 0.02, float("nan")])
def test_a_lead_out_of_range_is_a_config_error(lead):
    with pytest.raises(ConfigError, match="prewarm_s"):
        DriverConfig(prewarm_s=lead)


@pytest.mark.parametrize("dialect", ["a", "b"])
def test_the_driver_warms_up_between_scans_and_gives_the_same_scans(fake_lms_factory, dialect):
    fs = fake_lms_factory(beams=541, dialect=dialect)
    got = {}
    for lead in (0.0, 0.0005):
        fs.reset()
        config = DriverConfig(url=fs.url, step_deg=0.5, prewarm_s=lead, dialect=dialect)
        with Lms100.open(config) as sensor:
            scans = take(sensor, 60)
            got[lead] = (scans, sensor.stats)
    (off, off_stats), (on, on_stats) = got[0.0], got[0.0005]
    assert off_stats.prewarm_runs == 0 and off_stats.prewarm_missed == 0
    # every scan after the first had its warm-up or is counted as missed; a loaded machine
    # wakes the reader late for many, and those are skipped (GUARD_S), not run into the scan
    assert on_stats.prewarm_runs >= 1
    assert on_stats.prewarm_runs + on_stats.prewarm_missed >= 58
    for stats in (off_stats, on_stats):
        assert stats.lost_scans == 0 and stats.timeouts == 0 and stats.corrupt_telegrams == 0
    counters = [s.scan_counter for s in on]
    assert counters == list(range(counters[0], counters[0] + 60))
    assert all(s.ranges.shape == (541,) for s in on + off)


def test_a_failing_warm_up_turns_itself_off_and_costs_nothing(frame, caplog):
    sensor = Lms100(DriverConfig(prewarm_s=LEAD))
    warm = sensor._prewarm
    assert warm is not None
    warm.arrived(time.perf_counter(), *frame)  # the warm-up, run now, is in time

    class Broken:
        def convert(self, *args, **kwargs):
            raise RuntimeError("boom")

    sensor._converter = Broken()  # the conversion fails on the warm-up's copy
    sensor._warm_up(warm)  # raises nothing
    assert warm.off and warm.due() is None and "prewarm failed" in caplog.text
    sensor.close()
