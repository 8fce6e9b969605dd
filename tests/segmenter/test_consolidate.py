"""One wall, one line: pieces of one wall merge; a doorway, an occluder's shadow and a depth jump
are never bridged (segmenter.consolidate, through the hybrid)."""

from __future__ import annotations

import numpy as np
import pytest

from segmenter import make_segmenter
from segmenter.consolidate import (
    N_TOLERANCES,
    T_EPS,
    T_LAM,
    T_MAX_GAP,
    Tolerances,
    consolidate_lines,
)
from segmenter.fit import moments_of
from segmenter.params import Params
from segmenter.points import GeometryCache, prepare

from .synth import angles, cast

ANG = angles(0.5)


def wall_lines(lines, x: float, tol: float = 0.05):
    """The lines lying on the wall ``x = x`` (normal along the x axis)."""
    return [
        ln for ln in lines
        if abs(ln.start[0] - x) < tol and abs(ln.end[0] - x) < tol and ln.length > 0.3
    ]  # fmt: skip


def spans(ln, y0: float, y1: float) -> bool:
    lo, hi = sorted((ln.start[1], ln.end[1]))
    return lo < y0 and hi > y1


def pieces(r: np.ndarray, cut: tuple[int, int]):
    """The valid points of scan ``r`` and two lines on them: points ``[0, cut[0])`` and
    ``[cut[1], P)``, as ``consolidate`` takes them."""
    pts = prepare(r, ANG, GeometryCache(), range_min=0.05, range_max=20.0, gap_lambda_deg=6.0,
                  gap_sigma=0.03, isolated_max=0)  # fmt: skip
    n = pts.all_x.shape[0]
    m = np.stack(
        [moments_of(pts.all_x, pts.all_y, np.arange(u, v)) for u, v in ((0, cut[0]), (cut[1], n))]
    )
    return pts, m, np.array([0, cut[1]]), np.array([cut[0] - 1, n - 1])


def run(pts, m, first, last, r):
    """consolidate_lines of the lines on ``pts`` (its valid points), default tolerances."""
    tol = Tolerances.of(Params()).array()
    r = np.ascontiguousarray(r, dtype=np.float64)
    points = (pts.all_x, pts.all_y, pts.all_r, pts.all_theta, pts.all_beam)
    return consolidate_lines((m, first, last), points, (r, ANG, np.cos(ANG), np.sin(ANG)), tol)


def test_two_pieces_of_one_wall_merge_across_a_shut_gap():
    r = cast([((3.0, -4.0), (3.0, 4.0))], ANG, sigma=0.012, seed=0)
    n = int(np.isfinite(r).sum())
    pts, m, first, last = pieces(r, (n // 2 - 3, n // 2 + 3))  # 3 wall points between them
    r2 = r.copy()
    r2[pts.all_beam[n // 2]] *= 0.5  # and a lone spurious return among them
    k = pts.all_beam[n // 2 + 2]
    r2[k] += 0.05 / np.cos(ANG[k])  # and a lone reading 5 cm past the wall: the noise's tail
    m2, f2, l2, merged = run(pts, m, first, last, r2)
    assert merged and m2.shape[0] == 1
    assert m2[0, 0] == m[:, 0].sum() and (f2[0], l2[0]) == (first[0], last[1])


def test_tolerances_array_follows_the_kernel_indices():
    tol = Tolerances.of(Params(), eps=0.04)
    a = tol.array()
    assert a.shape == (N_TOLERANCES,)
    assert (a[T_EPS], a[T_MAX_GAP], a[T_LAM]) == (0.04, tol.max_gap, tol.lam)


def test_two_near_returns_in_a_gap_are_no_occluder():
    """Two adjacent returns 0.25 m from the sensor span 4 mm: spurious, not an object."""
    r = cast([((3.0, -4.0), (3.0, 4.0))], ANG, sigma=0.012, seed=0)
    n = int(np.isfinite(r).sum())
    pts, m, first, last = pieces(r, (n // 2 - 3, n // 2 + 3))
    r2 = r.copy()
    r2[pts.all_beam[n // 2 - 1 : n // 2 + 1]] = (0.25, 0.26)
    assert run(pts, m, first, last, r2)[3]


def test_pieces_stay_apart_when_the_gap_is_open_or_the_lines_differ():
    r = cast([((3.0, -4.0), (3.0, 4.0))], ANG, sigma=0.012, seed=0)
    n = int(np.isfinite(r).sum())
    pts, m, first, last = pieces(r, (n // 2 - 3, n // 2 + 3))
    seen_beyond = r.copy()
    seen_beyond[pts.all_beam[n // 2]] = 5.0  # one beam between them sees past the wall
    assert not run(pts, m, first, last, seen_beyond)[3]
    occluded = r.copy()
    occluded[pts.all_beam[n // 2 - 1 : n // 2 + 1]] = 1.5  # two adjacent beams on an object
    assert not run(pts, m, first, last, occluded)[3]
    # the second piece 4 cm behind the first: a step between two walls
    stepped = r.copy()
    right = pts.all_beam[n // 2 + 3 :]
    stepped[right] = r[right] + 0.04 / np.abs(np.cos(ANG[right]))
    pts, m, first, last = pieces(stepped, (n // 2 - 3, n // 2 + 3))
    assert not run(pts, m, first, last, stepped)[3]


@pytest.mark.parametrize("behind", [6.0, 15.0, 25.0])
def test_an_open_doorway_is_not_bridged(behind):
    door = (-0.45, 0.45)
    walls = [((3.0, -4.0), (3.0, door[0])), ((3.0, door[1]), (3.0, 4.0))]
    walls.append(((behind, -3.0), (behind, 3.0)))  # what the door shows (25 m: out of range)
    r = cast(walls, ANG, sigma=0.012, seed=1, range_max=30.0)
    r[r >= 20.0] = 20.0  # the sensor's max range: beyond everything indoors
    lines = wall_lines(make_segmenter()(r, ANG), 3.0)
    assert len(lines) == 2
    assert not any(spans(ln, door[0] + 0.05, door[1] - 0.05) for ln in lines)


def test_an_occluder_shadow_is_not_bridged():
    box = [((1.5, -0.2), (1.5, 0.2)), ((1.5, 0.2), (1.9, 0.2)), ((1.9, 0.2), (1.9, -0.2))]
    walls = [((3.0, -4.0), (3.0, 4.0)), *box]
    r = cast(walls, ANG, sigma=0.012, seed=2)
    lines = wall_lines(make_segmenter()(r, ANG), 3.0)
    assert len(lines) == 2
    assert not any(spans(ln, -0.3, 0.3) for ln in lines)  # the shadow is 3.0 * 0.2 / 1.5 wide


def test_a_depth_jump_is_not_joined():
    """A near wall piece ending in a corner and a parallel far wall 0.25 m behind it, both
    almost along the beams (grazing), mixed pixels at the jump: no line joins them."""
    near = [((1.0, 0.5), (6.0, 0.9)), ((6.0, 0.9), (6.0, 0.5))]
    far = [((6.0, 1.15), (14.0, 1.79))]
    r = cast(near + far, ANG, sigma=0.012, seed=3)
    theta = ANG
    jump = np.flatnonzero(np.abs(np.diff(r)) > 0.5)
    for k in jump[:2]:
        r[k] = 0.5 * (r[k] + r[k + 1])  # a mixed pixel
    lines = make_segmenter()(r, theta)
    for ln in lines:
        xs = sorted((ln.start[0], ln.end[0]))
        ys = (ln.start[1], ln.end[1])
        # a joined line would run from the near piece (x < 6) to the far wall (x > 6, y > 1.1)
        joined = xs[0] < 5.5 and xs[1] > 6.5 and max(ys) > 1.1 and min(ys) < 0.95
        assert not joined, ln


def _direction_gap_deg(m: np.ndarray) -> float:
    from segmenter.fit import fit_row

    a = [np.arctan2(*fit_row(m[i])[1::-1]) for i in range(2)]
    d = abs(a[0] - a[1]) % np.pi
    return float(np.degrees(min(d, np.pi - d)))


def test_short_noisy_pieces_of_one_wall_merge_though_their_directions_differ_by_3_deg():
    # a 0.6 m wall 1 m away as two 0.3 m pieces at 12 mm noise: each direction is known to
    # ~1.5 deg, so in some scans they differ by more than consolidate_angle_deg (3 deg) by noise
    # alone; the cap follows their 3 sigma (here ~6 deg), and they merge in every such scan
    tested = 0
    for seed in range(120):
        r = cast([((1.0, 0.1), (1.0, 0.7))], ANG, sigma=0.012, seed=seed)
        n = int(np.isfinite(r).sum())
        pts, m, first, last = pieces(r, (n // 2, n // 2))
        if not Params().consolidate_angle_deg < _direction_gap_deg(m) <= 5.0:
            continue
        tested += 1
        assert run(pts, m, first, last, r)[3], seed
    assert tested >= 5


def test_long_pieces_meeting_at_3_5_deg_stay_apart():
    # directions known to a tenth of a degree: the fixed cap holds (a bend, two walls)
    bend = 4.0 * np.tan(np.radians(3.5))
    r = cast([((3.0, -4.0), (3.0, 0.0)), ((3.0, 0.0), (3.0 + bend, 4.0))], ANG, sigma=0.002, seed=0)
    n = int(np.isfinite(r).sum())
    pts, m, first, last = pieces(r, (n // 2, n // 2))
    assert _direction_gap_deg(m) > 3.0
    assert not run(pts, m, first, last, r)[3]
