"""pytest fixtures for testing an LMS1xx client against the fake sensor, without hardware.

Installing scanseg registers this plugin (entry point ``pytest11``), so any test in that
environment can ask for the fixtures without importing anything::

    def test_my_client_streams(fake_lms):
        client = MyLidarClient(fake_lms.host, fake_lms.port)   # or fake_lms.url
        ...

``fake_lms``: a running fake LMS100 on 127.0.0.1 at an OS-picked port, already on and measuring
(CoLa-A, 50 Hz, 541 beams, the ``office`` scene). One server serves the whole session and is
reset for every test: clients dropped, device as new, counters at zero. Attributes ``host``,
``port``, ``url`` (``tcp://host:port``), ``ports``; ``stats()``, ``truth(scan_counter)``,
``wait_for(predicate)`` (see :class:`fakesensor.server.FakeSensor`).

``fake_lms_factory``: ``fake_lms_factory(**options)`` starts a sensor of its own (closed after
the test). Options: ``scene`` (built-in name, JSON map, map_server ``.yaml``), ``replay`` (a
capture file), ``dialect`` (``"a"``/``"b"``), ``beams`` (541 / 1081), ``frequency`` (Hz),
``faults`` (``--fault`` specs), ``pose``, ``path`` (waypoints), ``speed`` (m/s), ``walk``,
``seed``, ``ports`` (how many, default 1), and any :class:`~fakesensor.server.FakeSensor`
keyword (``warmup``, ``spinup``, ``lenient``, ``latency``, ...).
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from typing import Any

import pytest

_SOURCE_KEYS = ("scene", "replay", "pace", "pose", "walk", "path", "speed", "loop")


def make_fake_lms(
    *,
    beams: int | None = None,
    frequency: float | None = None,
    ports: int = 1,
    seed: int = 0,
    **options: Any,
) -> Any:
    """A started :class:`~fakesensor.server.FakeSensor` on 127.0.0.1 (see the module docstring
    for the options; ``source`` takes a ready :class:`~fakesensor.sources.ScanSource` instead of
    scene / replay / path)."""
    from fakesensor.options import build_source, scan_config
    from fakesensor.server import FakeSensor

    hz, resolution = scan_config(beams, frequency)
    resolution = options.pop("resolution", resolution)
    source_opts = {k: options.pop(k) for k in _SOURCE_KEYS if k in options}
    if "source" not in options:
        options["source"] = build_source(frequency=hz, seed=seed, **source_opts)
    elif source_opts:
        raise TypeError(f"give a source or {', '.join(source_opts)}, not both")
    options.setdefault("host", "127.0.0.1")
    sensor = FakeSensor(
        ports=(0,) * ports, frequency=hz, resolution=resolution, seed=seed, **options
    )
    sensor.start()
    return sensor


class SharedFakeLMS:
    """The session's one default sensor, started on first use and reset for every test."""

    def __init__(self) -> None:
        self._sensor: Any = None

    def fresh(self) -> Any:
        """The sensor, reset (a new one if a test closed it)."""
        if self._sensor is None or self._sensor.closed:
            self._sensor = make_fake_lms()
        else:
            self._sensor.reset()
        return self._sensor

    def threads(self) -> set[Any]:
        """The shared sensor's own threads (acceptor, scan clock), for leak checks."""
        return set(self._sensor._threads) if self._sensor is not None else set()

    def close(self) -> None:
        if self._sensor is not None:
            self._sensor.close()


@pytest.fixture(scope="session")
def fake_lms_server() -> Iterator[SharedFakeLMS]:
    """The session's shared fake sensor (``fake_lms`` hands it out, reset, to each test)."""
    shared = SharedFakeLMS()
    yield shared
    shared.close()


@pytest.fixture
def fake_lms(fake_lms_server: SharedFakeLMS) -> Any:
    """A running fake LMS100, on and measuring, fresh for this test (see the module docstring)."""
    return fake_lms_server.fresh()


@pytest.fixture
def fake_lms_factory() -> Iterator[Callable[..., Any]]:
    """``fake_lms_factory(**options)`` -> a started fake sensor, closed after the test."""
    started: list[Any] = []

    def make(**options: Any) -> Any:
        sensor = make_fake_lms(**options)
        started.append(sensor)
        return sensor

    yield make
    for sensor in started:
        sensor.close()
