"""Scan sources the pipeline runs on: anything with ``scans()``, ``stop()``, ``stats`` and
``identity`` (the driver's :class:`driver.lms100.Lms100` fits), and :class:`SyntheticSource`, a
simulated LMS100 in the process (a scene of :mod:`fakesensor.scene`, no TCP) for demos and for
sites without hardware.

``open_source(url, ...)`` turns a ``--sensor`` URL into a source: ``synthetic://SCENE`` (query
``rate`` Hz, default 50; ``seed``; ``count`` scans, default unlimited; ``cache`` scans simulated
once and cycled) or any driver URL
(``tcp://``, ``serial://``, pyserial URLs), opened through the driver.
"""

from __future__ import annotations

import math
import threading
import time
import urllib.parse
from collections.abc import Iterator
from dataclasses import fields, is_dataclass
from typing import Any, Protocol, runtime_checkable

import numpy as np

from driver.lms100 import DeviceIdentity, SourceStats
from driver.scan import LMS100_RANGE_MAX_M, Scan
from scanseg.errors import ConfigError


@runtime_checkable
class Source(Protocol):
    """What the pipeline reads scans from. ``scans()`` blocks in the pipeline's acquisition
    thread and ends after ``stop()`` (called from another thread)."""

    def scans(self) -> Iterator[Scan]: ...

    def stop(self) -> None: ...

    @property
    def stats(self) -> Any: ...

    @property
    def identity(self) -> Any: ...


def as_dict(obj: Any) -> dict[str, Any] | None:
    """A stats / identity snapshot as a msgpack-ready map (``None`` stays ``None``)."""
    if obj is None:
        return None
    if is_dataclass(obj) and not isinstance(obj, type):
        # one level: dataclasses.asdict deep-copies, 0.15 ms for the driver's stats
        raw = {f.name: getattr(obj, f.name) for f in fields(obj)}
    elif isinstance(obj, dict):
        raw = dict(obj)
    else:
        raw = {k: v for k, v in vars(obj).items() if not k.startswith("_")}
    return {k: _plain(v) for k, v in raw.items() if "password" not in k}


def _plain(v: Any) -> Any:
    if is_dataclass(v) and not isinstance(v, type):
        return as_dict(v)
    if isinstance(v, tuple | list):
        return [_plain(x) for x in v]
    if isinstance(v, dict):
        return {str(k): _plain(x) for k, x in v.items()}
    if isinstance(v, np.generic):
        return v.item()
    if v is None or isinstance(v, bool | int | float | str):
        return v
    return str(v)


class SyntheticSource:
    """A simulated LMS100: scans of ``scene`` (a built-in name or a JSON map file) at ``rate_hz``,
    ``step_deg`` apart (1.0 / 0.5 / 0.25 deg: 271 / 541 / 1081 beams), ``count`` scans or
    unlimited. ``cache`` > 0 simulates that many scans up front and cycles them (a cheap stream for
    load tests: the simulation costs a few ms per scan). Each scan is stamped with the host time
    at which it is handed out, as the driver stamps a received telegram; the first beam is one
    scan period earlier."""

    def __init__(
        self,
        scene: str = "office",
        *,
        rate_hz: float = 50.0,
        step_deg: float = 1.0,
        seed: int = 0,
        count: int | None = None,
        sigma: float = 0.012,
        cache: int = 0,
    ) -> None:
        if not (math.isfinite(rate_hz) and 0.0 < rate_hz <= 1000.0):
            raise ConfigError(f"synthetic rate must be in (0, 1000] Hz, got {rate_hz}")
        if cache < 0:
            raise ConfigError(f"synthetic cache must be >= 0, got {cache}")
        if count is not None and count < 0:
            raise ConfigError(f"synthetic count must be >= 0, got {count}")
        from fakesensor.scene import (  # lazy: the scene package is only needed here
            BeamGeometry,
            MeasurementModel,
            SceneSimulator,
            resolve_scene,
        )

        self.scene = resolve_scene(scene)
        self.geometry = BeamGeometry.lms100(step_deg)
        self._sim = SceneSimulator(
            self.scene, self.geometry, MeasurementModel(sigma=sigma), seed=seed
        )
        self.rate_hz = float(rate_hz)
        self.step_deg = float(step_deg)
        self.count = count
        self._cache = [np.array(self._sim.scan(i).ranges, dtype=np.float32) for i in range(cache)]
        for r in self._cache:
            r.flags.writeable = False
        self._stop = threading.Event()
        self._scans = 0
        self._state = "streaming"
        self._identity = DeviceIdentity(
            device_name="LMS100 (synthetic)",
            device_version="synthetic",
            firmware="scanseg",
            serial_number=0,
            scan_frequency_hz=self.rate_hz,
            resolution_deg=self.step_deg,
            output_range_deg=(-45.0, 225.0),
            dialect="none",
        )

    @property
    def stats(self) -> SourceStats:
        return SourceStats(state=self._state, scans=self._scans)

    @property
    def identity(self) -> DeviceIdentity:
        return self._identity

    def stop(self) -> None:
        self._stop.set()

    def make_scan(self, index: int, stamp: float | None = None) -> Scan:
        """Scan ``index`` of the simulation, stamped ``stamp`` (host Unix seconds; default: now,
        after the simulation, as a driver stamps a telegram once it has arrived)."""
        if self._cache:
            ranges = self._cache[index % len(self._cache)]
        else:
            ranges = np.array(self._sim.scan(index).ranges, dtype=np.float32)
            ranges.flags.writeable = False
        stamp = time.time() if stamp is None else stamp
        period = 1.0 / self.rate_hz
        return Scan(
            ranges=ranges,
            angle_min=self.geometry.angle_min,
            angle_increment=self.geometry.angle_increment,
            stamp=stamp,
            scan_time=stamp - period,
            time_increment=period * self.step_deg / 360.0,
            scan_period=period,
            device_time_us=int(index * period * 1e6) & 0xFFFFFFFF,
            scan_counter=index & 0xFFFF,
            telegram_counter=index & 0xFFFF,
            range_max=LMS100_RANGE_MAX_M,
            seq=index,
        )

    def scans(self) -> Iterator[Scan]:
        """Scans paced at ``rate_hz`` on the monotonic clock until ``stop()`` or ``count``."""
        period = 1.0 / self.rate_hz
        t0 = time.monotonic()
        index = 0
        try:
            while not self._stop.is_set() and (self.count is None or index < self.count):
                delay = t0 + index * period - time.monotonic()
                if delay > 0 and self._stop.wait(delay):
                    break
                if delay < -1.0:  # fell a second behind (suspended): restart the schedule
                    t0 = time.monotonic() - index * period
                scan = self.make_scan(index)
                self._scans += 1
                index += 1
                yield scan
        finally:
            self._state = "stopped"


def parse_synthetic_url(url: str) -> dict[str, Any]:
    """``synthetic://SCENE?rate=HZ&seed=N&count=N&cache=N`` -> SyntheticSource keywords."""
    parts = urllib.parse.urlsplit(url)
    scene = (parts.netloc + parts.path) or "office"
    query = urllib.parse.parse_qs(parts.query, keep_blank_values=True)
    kw: dict[str, Any] = {"scene": scene}
    conv = {
        "rate": ("rate_hz", float),
        "seed": ("seed", int),
        "count": ("count", int),
        "cache": ("cache", int),
    }
    for key, values in query.items():
        if key not in conv:
            raise ConfigError(f"{url}: unknown parameter {key!r} (known: rate, seed, count, cache)")
        name, typ = conv[key]
        try:
            kw[name] = typ(values[-1])
        except ValueError as exc:
            raise ConfigError(f"{url}: {key}={values[-1]!r} is not a number") from exc
    return kw


def open_source(
    url: str,
    *,
    dialect: str = "auto",
    frequency_hz: float | None = None,
    resolution_deg: float | None = None,
    step_deg: float = 1.0,
    password: str | None = None,
    watchdog_periods: float | None = None,
    status_poll_s: float | None = None,
    prewarm_ms: float | None = None,
) -> Source:
    """The source for a ``--sensor`` URL (call it in the acquisition thread). A driver source is
    returned before it connects: its first connection happens in ``scans()``, so the status
    shows the driver's counters while it connects (junk from a device that is not one, say)."""
    if url.startswith("synthetic:"):
        kw = parse_synthetic_url(url)
        if frequency_hz is not None:
            kw.setdefault("rate_hz", float(frequency_hz))
        return SyntheticSource(step_deg=step_deg, **kw)
    from driver.lms100 import DriverConfig, Lms100

    extra: dict[str, Any] = {} if password is None else {"password": password}
    if watchdog_periods is not None:
        extra["watchdog_periods"] = float(watchdog_periods)
    if status_poll_s:  # None or 0: no STlms poll
        extra["status_poll_s"] = float(status_poll_s)
    if prewarm_ms is not None:  # None: the driver's default
        extra["prewarm_s"] = float(prewarm_ms) / 1000.0
    cfg = DriverConfig(
        url=url,
        dialect=dialect,
        frequency_hz=frequency_hz,
        resolution_deg=resolution_deg,
        step_deg=step_deg,
        **extra,
    )
    return Lms100(cfg)
