"""The fast Line constructor builds the same frozen Line as the dataclass's own __init__."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from segmenter.line import Line, make_line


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
