"""segmenter.steps: a line across a door recess (two parallel surfaces a step apart) is two."""

from __future__ import annotations

import math

import numpy as np
import pytest

import segmenter
from segmenter.consolidate import Tolerances
from segmenter.fit import moments_of
from segmenter.params import Params
from segmenter.steps import split_steps

from .synth import angles, cast

#: a corridor wall at y = -1.27 with a door set back 12 cm (x 2.05 .. 3.0), seen at 1 deg
RECESS = [
    ((1.0, -1.27), (2.05, -1.27)),
    ((2.05, -1.27), (2.05, -1.39)),
    ((2.05, -1.39), (3.0, -1.39)),
    ((3.0, -1.39), (3.0, -1.25)),
    ((3.0, -1.25), (9.0, -1.25)),
]


def _direction_deg(line: segmenter.Line) -> float:
    dx, dy = line.end[0] - line.start[0], line.end[1] - line.start[1]
    return math.degrees(math.atan2(dy, dx))


@pytest.mark.parametrize("seed", [3, 4])
def test_a_line_across_a_door_recess_becomes_the_wall_and_the_recess(seed: int) -> None:
    ang = angles(1.0)
    r = cast(RECESS, ang, sigma=0.02, seed=seed)
    near = lambda lines: [ln for ln in lines if ln.first_beam > 80 and ln.last_beam < 112]  # noqa: E731
    # without the test one line spans both surfaces, 4-5 deg off each
    (across,) = near(segmenter.make_segmenter("hybrid", step_alpha=0.0)(r, ang))
    assert abs(_direction_deg(across)) > 3.0
    wall, recess = near(segmenter.make_segmenter("hybrid")(r, ang))
    assert wall.last_beam < recess.first_beam
    for line, y in ((wall, -1.27), (recess, -1.39)):
        assert abs(_direction_deg(line)) < 3.0
        assert abs(0.5 * (line.start[1] + line.end[1]) - y) < 0.03


def _points(segments: list[tuple[float, float, float, float, int]], sigma: float, seed: int):
    """Points along segments ``(x0, y0, x1, y1, n)``, noisy along the beam (range noise)."""
    rng = np.random.default_rng(seed)
    xs, ys = [], []
    for x0, y0, x1, y1, n in segments:
        t = np.linspace(0.0, 1.0, n)
        x, y = x0 + t * (x1 - x0), y0 + t * (y1 - y0)
        r = np.hypot(x, y)
        k = 1.0 + sigma * rng.standard_normal(n) / r
        xs.append(x * k)
        ys.append(y * k)
    x, y = np.concatenate(xs), np.concatenate(ys)
    return x, y, np.hypot(x, y), np.arctan2(y, x)


def _split(x, y, r, th, sigma: float, min_length: float = 0.4, alpha: float | None = None):
    p = Params()
    m = moments_of(x, y, np.arange(x.shape[0]))[None, :]
    first, last = np.array([0]), np.array([x.shape[0] - 1])
    tol = Tolerances.of(p, eps=0.05).array()
    return split_steps(
        (m, first, last), x, y, r, 0.05, p.eps_per_m, sigma, tol,
        p.step_alpha if alpha is None else alpha, 6.0,
        min_length,
    )  # fmt: skip


def test_two_parallel_pieces_a_step_apart_are_split_at_the_step() -> None:
    x, y, r, th = _points([(1.4, -1.27, 2.0, -1.27, 12), (2.1, -1.39, 2.9, -1.39, 12)], 0.005, 1)
    m, first, last, changed = _split(x, y, r, th, 0.005)
    # cut at the step; points beyond eps of the one line stay out of the pieces
    assert changed and m.shape[0] == 2 and m[0, 0] == 12.0 and m[1, 0] >= 10.0
    assert first[0] == 0 and last[0] == 11 and first[1] >= 12


def test_a_straight_wall_a_bend_and_a_step_of_two_short_pieces_stay_one_line() -> None:
    straight = _points([(1.4, -1.27, 2.9, -1.27, 24)], 0.005, 1)
    assert not _split(*straight, 0.005)[3]
    # two faces 15 deg apart (a bend, not a step): the curve and length tests judge it
    bend = _points([(1.4, -1.27, 2.0, -1.27, 12), (2.0, -1.27, 2.58, -1.43, 12)], 0.005, 1)
    assert not _split(*bend, 0.005)[3]
    # a step, but neither piece would be an output line: the one line is what the scan resolves
    step = _points([(1.4, -1.27, 2.0, -1.27, 12), (2.1, -1.39, 2.9, -1.39, 12)], 0.005, 1)
    assert not _split(*step, 0.005, min_length=1.0)[3]
    # no test at level 0: the step that is split above stays one line
    assert _split(*step, 0.005)[3] and not _split(*step, 0.005, alpha=0.0)[3]
