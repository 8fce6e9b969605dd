"""The fast Line constructors build the same frozen Line as the dataclass's own __init__."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from segmenter.line import Line, lines_of_rows, make_line

COV = np.array([[1e-4, 2e-6], [2e-6, 3e-5]])
ARGS = ((0.5, -1.0), (2.0, 1.5), 1.25, -0.75, COV, 17, 0.004, 12, 40)


def _same(fast: Line, slow: Line) -> None:
    assert type(fast) is Line
    for f in dataclasses.fields(Line):
        if f.name == "covariance":
            assert fast.covariance is slow.covariance
        else:
            assert getattr(fast, f.name) == getattr(slow, f.name)
    assert fast.to_dict() == slow.to_dict()
    with pytest.raises(dataclasses.FrozenInstanceError):
        fast.rho = 2.0  # type: ignore[misc]


def test_make_line_equals_init_and_stays_frozen() -> None:
    _same(make_line(*ARGS), Line(*ARGS))


def test_lines_of_rows_equal_init_in_order() -> None:
    other = ((3.0, 0.0), (3.0, 2.0), 3.0, 0.0, COV * 2, 9, 0.002, 50, 58)
    rows = [[*a[0], *a[1], a[2], a[3], a[6]] for a in (ARGS, other)]
    ints = [[a[5], a[7], a[8]] for a in (ARGS, other)]
    got = lines_of_rows(rows, ints, [ARGS[4], other[4]])
    assert len(got) == 2
    _same(got[0], Line(*ARGS))
    _same(got[1], Line(*other))
    assert lines_of_rows([], [], []) == []
