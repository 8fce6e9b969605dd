"""The clock filter on simulated arrivals: drift, offset, late arrivals, u32 wrap, restarts."""

from __future__ import annotations

import math
import random

import pytest

from driver.clock import U32, ClockFilter

PERIOD_US = 20_000  # 50 Hz
TX_LAG_US = 3_200  # transmission starts 3.2 ms after the scan start (LMS111)
WIRE_S = 0.000_15  # the least delay, wire + stack


def simulate(
    n: int,
    *,
    drift_ppm: float = 40.0,
    start_us: int = 1_948_810_585,
    host0: float = 1_700_000_000.0,
    late_fraction: float = 0.05,
    seed: int = 1,
):
    """Yield (device_start_us, device_tx_us, host_arrival, true_host_scan_start)."""
    rng = random.Random(seed)
    scale = 1.0 + drift_ppm * 1e-6
    dev = start_us
    for _ in range(n):
        dev += PERIOD_US + rng.randint(-170, 170)  # device period jitter as on the LMS111
        dev_start = dev % U32
        dev_tx = (dev + TX_LAG_US) % U32
        true_start = host0 + (dev - start_us) * 1e-6 * scale
        delay = WIRE_S + rng.expovariate(1 / 0.000_08)  # scheduling noise, mean 80 us
        if rng.random() < late_fraction:
            delay += rng.uniform(0.002, 0.030)  # late arrivals (a busy host)
        arrival = true_start + TX_LAG_US * 1e-6 * scale + delay
        yield dev_start, dev_tx, arrival, true_start


def run(f: ClockFilter, points):
    errors, samples = [], []
    for dev_start, dev_tx, arrival, true_start in points:
        s = f.update(dev_start, arrival, dev_tx)
        samples.append(s)
        errors.append(s.scan_time - true_start)
    return errors, samples


def test_settles_to_true_scan_start_despite_late_arrivals():
    f = ClockFilter()
    errors, samples = run(f, simulate(3000))
    assert samples[0].reset and not any(s.reset for s in samples[1:])
    settled = errors[1000:]
    # the error left is the least wire delay (150 us) plus a little: late arrivals do not pull it
    assert all(-1e-5 <= e < 0.000_45 for e in settled), (min(settled), max(settled))
    assert f.drift_ppm == pytest.approx(40.0, abs=10.0)
    stats = f.jitter()
    assert 2800 < stats.samples <= 2901 and stats.resets == 0  # counted once settled
    assert stats.residual_max_us > 2000  # the late arrivals are seen ...
    assert stats.period_jitter_max_us < stats.arrival_period_jitter_max_us  # ... and removed
    assert "ppm" in stats.describe()


def test_scan_time_never_after_arrival_minus_lag():
    f = ClockFilter()
    for dev_start, dev_tx, arrival, _ in simulate(500, late_fraction=0.3, seed=7):
        s = f.update(dev_start, arrival, dev_tx)
        assert s.scan_time <= arrival - TX_LAG_US * 1e-6 + 1e-9


def test_u32_wrap_is_continuous():
    f = ClockFilter()
    start = U32 - 5_000_000  # 5 s before the wrap
    errors, samples = run(f, simulate(1500, start_us=start, seed=3))
    assert not any(s.reset for s in samples[1:])
    assert max(abs(e) for e in errors[800:]) < 0.000_5


def test_device_restart_restarts_the_filter():
    f = ClockFilter()
    pts = list(simulate(600, seed=4))
    run(f, pts)
    # the device restarts: its counter begins near zero while the host clock runs on
    last_arrival = pts[-1][2]
    restarted = list(simulate(600, start_us=3_000_000, host0=last_arrival + 2.0, seed=5))
    errors, samples = run(f, restarted)
    assert samples[0].reset and f.resets == 1
    assert not any(s.reset for s in samples[1:])
    assert max(abs(e) for e in errors[300:]) < 0.000_5


def test_long_silence_restarts():
    f = ClockFilter(max_gap_s=5.0)
    pts = list(simulate(100, seed=6))
    run(f, pts)
    dev_start, dev_tx, arrival, _ = pts[-1]
    s = f.update((dev_start + 60_000_000) % U32, arrival + 60.0, (dev_tx + 60_000_000) % U32)
    assert s.reset


def test_first_sample_uses_the_transmission_lag():
    f = ClockFilter()
    s = f.update(1000, 50.0, 1000 + 3200)
    assert s.scan_time == pytest.approx(50.0 - 0.0032)
    assert s.residual_s == 0.0
    # a nonsense transmission time (before the start) falls back to the start time
    g = ClockFilter()
    assert g.update(10_000, 50.0, 5).scan_time == pytest.approx(50.0)


def test_jitter_on_empty_filter_is_nan():
    stats = ClockFilter().jitter()
    assert stats.samples == 0 and math.isnan(stats.residual_median_us)


def test_bad_parameters():
    with pytest.raises(ValueError):
        ClockFilter(buckets=1)
