"""The field-evaluation configuration of the emulated device: ``sRA field000`` .. ``field029``.

Typed values (the ``FIELD_CONFIG`` layout of :mod:`driver.cola.layouts`) of the real LMS111
answers in cola-lms1xx.md Appendix A; the codec encodes them per dialect. field030 and above do
not exist (``sFA 3``). Angles in 1/10000 deg, distances in mm.
"""

from __future__ import annotations

from typing import Any

#: Number of field variables the device has (field000 .. field029).
N_FIELDS = 30

_HEAD = (1.0, 0.0, 5000, -450000)  # distance scale, distance offset, angle step, angle offset

#: field000: segmented field 1, 41 points: beam 410..450, start distance 0xFFFF, stop distances.
_FIELD0_STOPS = (
    0x176, 0x175, 0x171, 0x15F, 0x154, 0x151, 0x151, 0x151, 0x151, 0x151, 0x151, 0x151,
    0x152, 0x153, 0x146, 0x146, 0x146, 0x149, 0x149, 0x14B, 0x149, 0x149, 0x149, 0x14A,
    0x143, 0x143, 0x143, 0x148, 0x148, 0x148, 0x14D, 0x14E, 0x14C, 0x14A, 0x147, 0x147,
    0x147, 0x14A, 0x146, 0x146, 0x146,
)  # fmt: skip


def _segmented() -> tuple[int, ...]:
    points: list[int] = [len(_FIELD0_STOPS)]
    for k, stop in enumerate(_FIELD0_STOPS):
        points += [410 + k, 0xFFFF, stop]
    return tuple(points)


def field_value(index: int) -> tuple[Any, ...] | None:
    """The typed arguments of ``sRA field<index>``, or ``None`` when the field does not exist."""
    if not 0 <= index < N_FIELDS:
        return None
    if index == 0:  # segmented, field 1
        return (*_HEAD, 2, 1, _segmented(), None, None, None, 1, "FIELD1", 0)
    if index == 1:  # rectangle, field 2: ref angle, ref distance, rotation -7 deg, 400 x 100 mm
        return (*_HEAD, 1, 2, None, (1696951, 1118, -70000, 400, 100), None, None, 1, "FIELD2", 0)
    if index == 2:  # dynamic, field 3
        dynamic = (1800000, 1000, 0, 2000, 1000, 5000, 2000)
        return (*_HEAD, 3, 3, None, None, None, dynamic, 1, "FIELD3", 0)
    if index < 10:  # type 2, number 0, nothing configured
        return (*_HEAD, 2, 0, None, None, None, None, 1, "", 0)
    return (0,)
