"""segmenter.explained: a line whose points the other lines explain (a bridge) is dropped."""

from __future__ import annotations

import itertools
import math

import numpy as np

import segmenter
from segmenter.explained import explained

EPS = 0.03


def _normal(p: tuple[float, float], q: tuple[float, float]) -> tuple[float, float, float]:
    """(c, s, rho) of the line through p and q, rho >= 0."""
    a = math.atan2(q[1] - p[1], q[0] - p[0]) + math.pi / 2
    c, s = math.cos(a), math.sin(a)
    rho = p[0] * c + p[1] * s
    return (c, s, rho) if rho >= 0 else (-c, -s, -rho)


#: a line: two points on it (m), its inliers, its first and last point index
Spec = tuple[tuple[float, float], tuple[float, float], int, int, int]


def _drop(
    lines: list[Spec], x: np.ndarray, y: np.ndarray, share: float = 0.5, n_min: float = 8.0
) -> list[bool]:
    """explained() of ``lines`` over the points ``x``, ``y`` ``(A,)`` m."""
    rows = np.zeros((len(lines), 7))
    for row, (p, q, _, _, _) in zip(rows, lines, strict=True):
        c, s, row[4] = _normal(p, q)
        row[5] = math.atan2(s, c)
    n = np.array([k for _, _, k, _, _ in lines], dtype=np.int64)
    ends = np.array([(f, e) for _, _, _, f, e in lines], dtype=np.intp)
    r = np.hypot(x, y)
    return explained(rows, n, ends, x, y, r, EPS, 0.0, share, n_min).tolist()


def test_a_line_bridging_two_parallel_walls_at_a_step_is_dropped() -> None:
    # wall A (points 0..49, y = 1) and wall C 5 cm behind it (points 50..99, y = 1.05); B runs
    # across the step from A's second half to C's first, within eps of both there
    x = np.concatenate([np.linspace(-1.0, -0.02, 50), np.linspace(0.0, 0.98, 50)])
    y = np.concatenate([np.full(50, 1.0), np.full(50, 1.05)])
    a = ((-1.0, 1.0), (-0.02, 1.0), 50, 0, 49)
    b = ((-0.4, 1.0), (0.4, 1.05), 20, 30, 70)
    c = ((0.0, 1.05), (0.98, 1.05), 50, 50, 99)
    assert _drop([a, b, c], x, y) == [False, True, False]
    assert _drop([a, b, c], x, y, share=0.0) == [False, False, False]


def test_two_walls_meeting_in_a_corner_both_stay() -> None:
    # A along y = 1 (points 0..49), D along x = 0 away from the sensor (points 48..97): they
    # share the two corner points only
    x = np.concatenate([np.linspace(-1.0, 0.0, 50), np.zeros(48)])
    y = np.concatenate([np.full(50, 1.0), np.linspace(1.02, 2.0, 48)])
    a = ((-1.0, 1.0), (0.0, 1.0), 50, 0, 49)
    d = ((0.0, 1.0), (0.0, 2.0), 48, 48, 97)
    assert _drop([a, d], x, y) == [False, False]


def test_of_two_duplicates_the_one_with_fewer_points_goes() -> None:
    x = np.linspace(-1.0, 1.0, 60)
    y = np.full(60, 2.0)
    long_ = ((-1.0, 2.0), (1.0, 2.0), 60, 0, 59)
    short = ((-0.5, 2.0), (0.5, 2.0), 20, 15, 45)
    assert _drop([long_, short], x, y) == [False, True]


def _shared_beams(lines: list[segmenter.Line]) -> list[tuple[int, int]]:
    return [
        (i, j)
        for i, j in itertools.combinations(range(len(lines)), 2)
        if min(lines[i].last_beam, lines[j].last_beam)
        - max(lines[i].first_beam, lines[j].first_beam)
        >= 2
    ]


def test_the_corridor_step_of_the_tuning_set_gives_no_overlapping_lines() -> None:
    # scan 374 of the tuning set (a corridor at 541 beams): a wall steps back 10 cm, and RANSAC
    # drew a third line from the end of one piece to the start of the other
    from harness.eval_suite import SUITES, make_cases

    case = next(itertools.islice(make_cases(SUITES["default"], 0, "tuning"), 374, None))
    r, ang = case.scan.ranges, case.scan.angles
    before = segmenter.make_segmenter("hybrid", explained_share=0.0)(r, ang)
    after = segmenter.make_segmenter("hybrid")(r, ang)
    assert len(_shared_beams(before)) == 2
    assert _shared_beams(after) == []
    assert len(after) == len(before) - 1
    kept = {(ln.first_beam, ln.last_beam) for ln in after}
    assert kept <= {(ln.first_beam, ln.last_beam) for ln in before}
