"""Device-to-host clock mapping: scan times a mapping stack can trust (sans-IO, no clock inside).

The LMS1xx stamps each scan with its own microsecond counter (``time_since_startup_us`` at scan
start, ``time_of_transmission_us`` when the telegram left; u32, wraps after 2**32 us = 71.6 min).
The host sees each telegram arrive at ``host = offset + (1 + drift) * device + delay`` with a
delay that is never negative: a fixed part (wire, stack) plus late arrivals (scheduling, queueing).

:class:`ClockFilter` estimates ``offset`` and ``drift`` from the *lower envelope* of those points,
so late arrivals do not pull it (the idea of SICK's software PLL, done as a min-filter):

* points are unwrapped to a continuous device time (u32 wrap handled; a jump that the host clock
  does not confirm is a device restart or a clock step and restarts the filter);
* every ``bucket`` consecutive points keep only the one with the smallest ``host - device``
  (the least delayed);
* the last ``buckets`` minima (a sliding window, 20 s at 50 Hz) get a least-squares line
  ``host = a + b * device``, refitted whenever a bucket closes; before two buckets exist the
  running minimum with slope 1 is used.

The line is anchored on the *transmission* time (what the arrival really follows), and the scan's
start time is then mapped through it: ``scan_time = a + b * device_start``. What stays in the
offset is the smallest wire + stack delay seen (about 0.1 ms for a 1.2 KB scan on 100 Mbit/s).
"""

from __future__ import annotations

import itertools
import math
from collections import deque
from dataclasses import dataclass

from driver.cola.telegram import fast_new

U32 = 1 << 32
#: A device clock within this many parts per million of the host's (crystal spec is ~100 ppm).
MAX_DRIFT_PPM = 1000.0


@dataclass(frozen=True)
class ClockSample:
    """The filter's answer for one scan (times in host seconds, like the ``host_time`` given)."""

    scan_time: float  #: host time of the scan's first beam
    predicted_arrival: float  #: host time the telegram would arrive with the least delay
    residual_s: float  #: arrival - predicted arrival (>= 0 except while the envelope settles)
    drift_ppm: float  #: estimated device clock rate error, (b - 1) * 1e6
    reset: bool  #: True if this sample restarted the filter (first sample, restart, clock step)


@dataclass(frozen=True)
class JitterStats:
    """Arrival jitter against the filter (microseconds), over the last ``stats_window`` samples
    taken once the filter has settled (its first line fit, ``2 * bucket`` samples after a start).

    ``residual_*`` are arrival - predicted arrival (what the filter removes from ``stamp``);
    ``period_jitter_*`` the spread of consecutive ``scan_time`` differences around their median
    (what is left in ``scan_time``); ``arrival_period_jitter_*`` the same for raw arrival times.
    """

    samples: int
    resets: int
    drift_ppm: float
    residual_median_us: float
    residual_p95_us: float
    residual_p99_us: float
    residual_max_us: float
    residual_std_us: float
    arrival_period_jitter_std_us: float
    arrival_period_jitter_max_us: float
    period_jitter_std_us: float
    period_jitter_max_us: float

    def describe(self) -> str:
        return (
            f"{self.samples} scans, drift {self.drift_ppm:+.1f} ppm, {self.resets} resets; "
            f"arrival - estimate: median {self.residual_median_us:.0f} us, "
            f"p95 {self.residual_p95_us:.0f} us, p99 {self.residual_p99_us:.0f} us, "
            f"max {self.residual_max_us:.0f} us; period jitter (std/max): arrivals "
            f"{self.arrival_period_jitter_std_us:.0f}/{self.arrival_period_jitter_max_us:.0f} us, "
            f"scan_time {self.period_jitter_std_us:.1f}/{self.period_jitter_max_us:.1f} us"
        )


class ClockFilter:
    """Lower-envelope (min-filter + line fit) estimate of host time from the device's us counter.

    ``bucket`` points per minimum, ``buckets`` minima in the fit window; ``max_gap_s`` is the
    longest silence over which the device clock is still trusted to run on (beyond it, or when the
    device clock disagrees with the host's by more than ``restart_tolerance_s``, the filter
    restarts). ``stats_window`` samples are kept for :meth:`jitter`.
    """

    def __init__(
        self,
        *,
        bucket: int = 50,
        buckets: int = 20,
        max_gap_s: float = 30.0,
        restart_tolerance_s: float = 0.5,
        stats_window: int = 3000,
    ) -> None:
        if bucket < 1 or buckets < 2:
            raise ValueError("ClockFilter: bucket >= 1 and buckets >= 2 required")
        self.bucket = bucket
        self.buckets = buckets
        self.max_gap_s = max_gap_s
        self.restart_tolerance_s = restart_tolerance_s
        self.resets = 0
        self._residuals: deque[float] = deque(maxlen=stats_window)
        self._arrivals: deque[float] = deque(maxlen=stats_window)
        self._scan_times: deque[float] = deque(maxlen=stats_window)
        self.reset()

    def reset(self) -> None:
        """Forget everything (a new session, a device known to have restarted)."""
        self._last_raw: int | None = None
        self._ext_base = 0  # added to the raw counter (wraps seen so far * 2**32)
        self._ref_dev_us = 0  # extended device time of the first point of this epoch
        self._ref_host = 0.0  # host time of the first point of this epoch
        self._last_host = 0.0
        self._minima: deque[tuple[float, float]] = deque(maxlen=self.buckets)
        self._cur_min: tuple[float, float] | None = None  # (dev_s, host_rel) least delayed
        self._cur_n = 0
        self._a = 0.0  # host_rel = a + b * dev_s
        self._b = 1.0
        self._floor: float | None = None  # running min of host_rel - dev_s (startup model)

    @property
    def drift_ppm(self) -> float:
        return (self._b - 1.0) * 1e6

    def _unwrap(self, raw_us: int, host_time: float) -> tuple[int, bool]:
        """Extended device time for ``raw_us`` and whether the filter must restart."""
        raw_us &= U32 - 1
        if self._last_raw is None:
            return raw_us, True
        host_elapsed = host_time - self._last_host
        delta = (raw_us - self._last_raw) % U32  # forward distance, wrap included
        dev_elapsed = delta / 1e6
        if host_elapsed > self.max_gap_s or abs(dev_elapsed - host_elapsed) > max(
            self.restart_tolerance_s, 0.05 * host_elapsed
        ):
            return raw_us, True
        ext = self._ext_base + raw_us
        if raw_us < self._last_raw:  # wrapped
            ext += U32
        return ext, False

    def update(
        self, device_start_us: int, host_time: float, device_tx_us: int | None = None
    ) -> ClockSample:
        """Feed one scan: its device start time, its host arrival time (s), its device send time.

        Returns the scan's estimated host time. ``device_tx_us`` (time of transmission) is used
        as the anchor when it lies 0..1 s after the start; otherwise the start time is.
        """
        start_raw = device_start_us & (U32 - 1)
        tx_raw = start_raw
        if device_tx_us is not None:
            lag = (int(device_tx_us) - start_raw) % U32
            if lag <= 1_000_000:
                tx_raw = (start_raw + lag) % U32
        ext_tx, restart = self._unwrap(tx_raw, host_time)
        if restart:
            if self._last_raw is not None:
                self.resets += 1
            self.reset()
            self._ref_dev_us = tx_raw
            self._ref_host = host_time
            ext_tx = tx_raw
        elif tx_raw < (self._last_raw or 0):
            self._ext_base += U32
        self._last_raw = tx_raw
        self._last_host = host_time

        lag_s = ((tx_raw - start_raw) % U32) / 1e6
        dev_s = (ext_tx - self._ref_dev_us) / 1e6  # transmission time, s since epoch start
        host_rel = host_time - self._ref_host

        # the startup floor and the current bucket minimum
        d = host_rel - dev_s
        if self._floor is None or d < self._floor:
            self._floor = d
        if self._cur_min is None or d < self._cur_min[1] - self._cur_min[0]:
            self._cur_min = (dev_s, host_rel)
        self._cur_n += 1
        if self._cur_n >= self.bucket:
            self._minima.append(self._cur_min)
            self._cur_min = None
            self._cur_n = 0
            if len(self._minima) >= 2:
                self._fit()

        if len(self._minima) >= 2:
            predicted = self._a + self._b * dev_s
            # a point below the line: the envelope moved down (drift or a quicker path); take it
            if host_rel < predicted:
                self._a += host_rel - predicted
                predicted = host_rel
        else:
            predicted = self._floor + dev_s
        start_rel = predicted - self._b * lag_s
        scan_time = self._ref_host + start_rel
        residual = host_rel - predicted
        if len(self._minima) >= 2:  # settled: the jitter numbers describe the fitted filter
            self._residuals.append(residual)
            self._arrivals.append(host_time)
            self._scan_times.append(scan_time)
        fields = {
            "scan_time": scan_time,
            "predicted_arrival": self._ref_host + predicted,
            "residual_s": residual,
            "drift_ppm": self.drift_ppm,
            "reset": restart,
        }
        return fast_new(ClockSample, fields)  # a frozen dataclass, built without its __init__

    def _fit(self) -> None:
        pts = self._minima
        n = len(pts)
        mx = sum(p[0] for p in pts) / n
        my = sum(p[1] for p in pts) / n
        sxx = sum((p[0] - mx) ** 2 for p in pts)
        if sxx <= 0:
            return
        b = sum((p[0] - mx) * (p[1] - my) for p in pts) / sxx
        lim = MAX_DRIFT_PPM * 1e-6
        b = min(max(b, 1.0 - lim), 1.0 + lim)
        a = my - b * mx
        # keep the line under every minimum (lower envelope, not a mean through them)
        a += min(p[1] - (a + b * p[0]) for p in pts)
        self._a, self._b = a, b

    def scale(self) -> float:
        """Host seconds per device second (1 + drift)."""
        return self._b

    def jitter(self) -> JitterStats:
        """Arrival jitter numbers over the kept samples (see :class:`JitterStats`)."""
        res = sorted(r * 1e6 for r in self._residuals)
        n = len(res)

        def pct(q: float) -> float:
            return res[min(n - 1, round(q * (n - 1)))] if res else math.nan

        mean = sum(res) / n if n else math.nan
        std = math.sqrt(sum((r - mean) ** 2 for r in res) / n) if n else math.nan
        arr_std, arr_max = _period_jitter(list(self._arrivals))
        st_std, st_max = _period_jitter(list(self._scan_times))
        return JitterStats(
            samples=n,
            resets=self.resets,
            drift_ppm=self.drift_ppm,
            residual_median_us=pct(0.5),
            residual_p95_us=pct(0.95),
            residual_p99_us=pct(0.99),
            residual_max_us=res[-1] if res else math.nan,
            residual_std_us=std,
            arrival_period_jitter_std_us=arr_std,
            arrival_period_jitter_max_us=arr_max,
            period_jitter_std_us=st_std,
            period_jitter_max_us=st_max,
        )


def _period_jitter(times: list[float]) -> tuple[float, float]:
    """Std and max |deviation| (us) of consecutive differences from their median."""
    if len(times) < 3:
        return math.nan, math.nan
    diffs = [b - a for a, b in itertools.pairwise(times)]
    med = sorted(diffs)[len(diffs) // 2]
    # differences far from the median (a lost scan, a restart) are gaps, not jitter
    devs = [(d - med) * 1e6 for d in diffs if abs(d - med) < 0.5 * med]
    if not devs:
        return math.nan, math.nan
    m = sum(devs) / len(devs)
    std = math.sqrt(sum((x - m) ** 2 for x in devs) / len(devs))
    return std, max(abs(x) for x in devs)
