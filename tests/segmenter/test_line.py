"""The fast Line constructor builds the same frozen Line as the dataclass's own __init__."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from segmenter.line import Line, lines_of_rows, make_line


def test_make_line_equals_init_and_stays_frozen() -> None:
    cov = np.array([[1e-4, 2e-6], [2e-6, 3e-5]])
    args = ((0.5, -1.0), (2.0, 1.5), 1.25, -0.75, cov, 17, 0.004, 12, 40)
    fast = make_line(*args)
    slow = Line(*args)
    assert type(fast) is Line
    for f in dataclasses.fields(Line):
        assert getattr(fast, f.name) is getattr(slow, f.name)
    assert fast.to_dict() == slow.to_dict()
    with pytest.raises(dataclasses.FrozenInstanceError):
        fast.rho = 2.0  # type: ignore[misc]


def test_lines_of_rows_equal_init_in_order() -> None:
    cov = np.array([[1e-4, 2e-6], [2e-6, 3e-5]])
    items = [
        ((0.5, -1.0), (2.0, 1.5), 1.25, -0.75, cov, 17, 0.004, 12, 40),
        ((3.0, 0.0), (3.0, 2.0), 3.0, 0.0, cov * 2, 9, 0.002, 50, 58),
    ]
    rows = [[*a[0], *a[1], a[2], a[3], a[6]] for a in items]
    ints = [[a[5], a[7], a[8]] for a in items]
    got = lines_of_rows(rows, ints, [a[4] for a in items])
    assert [type(ln) for ln in got] == [Line, Line]
    for ln, args in zip(got, items, strict=True):
        want = Line(*args)
        for f in dataclasses.fields(Line):
            if f.name == "covariance":
                assert ln.covariance is want.covariance
            else:
                assert getattr(ln, f.name) == getattr(want, f.name)
        assert ln.to_dict() == want.to_dict()
    assert lines_of_rows([], [], []) == []
