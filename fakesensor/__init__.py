"""The LMS100 emulator ("fake sensor"): a device model on the shared CoLa codec, a TCP server,
scan sources (synthetic scenes with ground truth, replays of recordings) and fault injection.

>>> from fakesensor import FakeSensor
>>> with FakeSensor(ports=(0,), dialect="b") as fs:   # doctest: +SKIP
...     url = fs.url    # on and measuring at once: tcp://127.0.0.1:PORT

Modules: :mod:`~fakesensor.device` (state machine), :mod:`~fakesensor.server` (TCP),
:mod:`~fakesensor.sources` (scenes, replay), :mod:`~fakesensor.faults` (``--fault`` grammar),
:mod:`~fakesensor.fields` (field configuration), :mod:`~fakesensor.scene` (synthetic scenes,
occupancy grids, walked paths), :mod:`~fakesensor.options` (user options -> source),
:mod:`~fakesensor.pytest_plugin` (the ``fake_lms`` fixtures), :mod:`~fakesensor.ratecheck`
(measures the streaming rate and the sensor's CPU).
"""

from __future__ import annotations

from typing import Any

__all__ = ["FakeSensor"]


def __getattr__(name: str) -> Any:  # lazy: importing fakesensor.scene stays light
    if name == "FakeSensor":
        from fakesensor.server import FakeSensor

        return FakeSensor
    raise AttributeError(f"module 'fakesensor' has no attribute {name!r}")
