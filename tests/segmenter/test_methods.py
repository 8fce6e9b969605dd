"""The segmenters on simple, exactly known scans: walls, corners, outliers, gaps, grazing walls."""

from __future__ import annotations

import math

import numpy as np
import pytest

from segmenter import METHODS, Line, make_segmenter
from segmenter.errors import SegmenterError

from .synth import angles, cast

ANG = angles(0.5)


def _check_line(line: Line) -> None:
    assert isinstance(line, Line)
    assert line.rho >= 0.0 and -math.pi < line.alpha <= math.pi
    assert line.covariance.shape == (2, 2) and np.all(np.isfinite(line.covariance))
    assert line.covariance[0, 0] > 0 and line.covariance[1, 1] > 0
    assert line.n_inliers >= 2 and 0 <= line.first_beam <= line.last_beam
    assert math.isfinite(line.rms) and line.rms >= 0
    for p in (line.start, line.end):  # endpoints lie on the line
        assert abs(p[0] * math.cos(line.alpha) + p[1] * math.sin(line.alpha) - line.rho) < 1e-9


def _main(lines: list[Line]) -> Line:
    return max(lines, key=lambda ln: ln.length)


def _assert_whole_wall(lines: list[Line], n_beams: int, rho: float) -> None:
    """``lines`` are one line over all ``n_beams`` beams, ``rho`` m (1 cm) from the sensor."""
    assert len(lines) == 1
    assert lines[0].first_beam == 0 and lines[0].last_beam == n_beams - 1
    assert lines[0].rho == pytest.approx(rho, abs=0.01)


@pytest.mark.parametrize("method", METHODS)
def test_straight_wall_is_one_line(method: str) -> None:
    a = ANG[np.abs(ANG) < math.pi / 4]
    r = cast([((3.0, -4.0), (3.0, 4.0))], a, sigma=0.01, seed=1)
    lines = make_segmenter(method, rng=0)(r, a)
    assert len(lines) == 1
    (ln,) = lines
    _check_line(ln)
    assert ln.rho == pytest.approx(3.0, abs=0.01)
    assert ln.alpha == pytest.approx(0.0, abs=0.01)
    assert ln.start == pytest.approx((3.0, 3.0 * math.tan(a[0])), abs=0.03)
    assert ln.end == pytest.approx((3.0, 3.0 * math.tan(a[-1])), abs=0.03)
    assert ln.first_beam == 0 and ln.last_beam == a.shape[0] - 1
    assert ln.n_inliers >= a.shape[0] - 3
    assert ln.rms == pytest.approx(0.01, abs=0.004)


@pytest.mark.parametrize("method", METHODS)
def test_corner_gives_two_lines_meeting_at_the_corner(method: str) -> None:
    r = cast([((3.0, -3.0), (3.0, 2.0)), ((3.0, 2.0), (-2.0, 2.0))], ANG, sigma=0.005, seed=2)
    lines = sorted(make_segmenter(method, rng=0)(r, ANG), key=lambda ln: ln.first_beam)
    assert len(lines) == 2
    a, b = lines
    for ln in lines:
        _check_line(ln)
    assert a.rho == pytest.approx(3.0, abs=0.01) and a.alpha == pytest.approx(0.0, abs=0.01)
    assert b.rho == pytest.approx(2.0, abs=0.01) and b.alpha == pytest.approx(math.pi / 2, abs=0.01)
    assert math.dist(a.end, (3.0, 2.0)) < 0.06
    assert math.dist(b.start, (3.0, 2.0)) < 0.06


@pytest.mark.parametrize("step", [1.0, 0.5, 0.25])
def test_single_beam_outliers_do_not_cut_a_wall(step: float) -> None:
    a = angles(step)
    a = a[(a > -1.0) & (a < 1.0)]
    r = cast([((2.5, -6.0), (2.5, 6.0))], a, sigma=0.01, seed=3)
    k = a.shape[0] // 2
    r[k] = 1.2  # a spurious short return
    r[k // 2] = r[k // 2] - 0.3  # an outlier close to the wall
    _assert_whole_wall(make_segmenter("hybrid", rng=0)(r, a), a.shape[0], 2.5)


def test_literal_split_is_cut_by_an_outlier_the_hybrid_is_not() -> None:
    a = ANG[(ANG > -1.0) & (ANG < 1.0)]
    r = cast([((2.5, -6.0), (2.5, 6.0))], a, sigma=0.005, seed=4)
    r[40] -= 0.25
    r[41] -= 0.02
    assert len(make_segmenter("hybrid")(r, a)) == 1
    assert len(make_segmenter("split")(r, a)) > 1


def test_collinear_pieces_across_a_small_gap_merge() -> None:
    a = ANG[(ANG > -1.0) & (ANG < 1.0)]
    r = cast([((3.0, -6.0), (3.0, 6.0))], a, sigma=0.01, seed=5)
    k = a.shape[0] // 2
    r[k : k + 3] = np.nan  # three beams without echo
    r[k + 3] = 1.0  # and a spurious return next to them
    _assert_whole_wall(make_segmenter("hybrid", rng=0)(r, a), a.shape[0], 3.0)


def test_a_post_in_front_of_a_wall_is_an_occluder_not_a_gap() -> None:
    # a 5 cm post 1 m in front of the wall hides a few beams: the wall is seen as two pieces
    a = ANG[(ANG > -1.0) & (ANG < 1.0)]
    wall = ((3.0, -6.0), (3.0, 6.0))
    post = ((2.0, -0.025), (2.0, 0.025))
    r = cast([wall, post], a, sigma=0.005, seed=10)
    hidden = np.flatnonzero(r < 2.5)
    assert 2 <= hidden.shape[0] <= 4
    lines = sorted(make_segmenter("hybrid", rng=0)(r, a), key=lambda ln: ln.first_beam)
    assert len(lines) == 2
    assert lines[0].last_beam == hidden[0] - 1 and lines[1].first_beam == hidden[-1] + 1
    assert all(ln.rho == pytest.approx(3.0, abs=0.01) for ln in lines)


def test_far_grazing_wall_stays_one_line() -> None:
    # a corridor wall 1.5 m to the right, seen from 1 m to 11 m ahead: beams metres apart far out
    a = angles(0.5)
    r = cast([((1.0, -1.5), (11.0, -1.5))], a, sigma=0.012, seed=6)
    lines = make_segmenter("hybrid", rng=0)(r, a)
    main = _main(lines)
    assert main.rho == pytest.approx(1.5, abs=0.02)
    assert main.alpha == pytest.approx(-math.pi / 2, abs=0.01)
    assert main.length > 9.0
    assert len(lines) == 1


def test_mixed_pixel_between_depth_levels_is_not_a_line_point() -> None:
    a = ANG[(ANG > -0.8) & (ANG < 0.8)]
    r = cast([((2.0, -3.0), (2.0, 0.0)), ((4.0, 0.02), (4.0, 5.0))], a, sigma=0.005, seed=7)
    edge = int(np.flatnonzero(np.diff(np.nan_to_num(r)) > 1.0)[0])
    r[edge + 1] = 3.0  # the beam that straddles the edge reads in between
    lines = sorted(make_segmenter("hybrid", rng=0)(r, a), key=lambda ln: ln.first_beam)
    assert len(lines) == 2
    assert lines[0].last_beam == edge and lines[1].first_beam == edge + 2
    assert lines[0].rho == pytest.approx(2.0, abs=0.01)
    assert lines[1].rho == pytest.approx(4.0, abs=0.01)


@pytest.mark.parametrize("method", METHODS)
def test_deterministic_for_a_seed(method: str) -> None:
    r = cast([((3.0, -3.0), (3.0, 2.0)), ((3.0, 2.0), (-2.0, 2.0))], ANG, sigma=0.02, seed=8)
    r[::17] = 0.5
    one = make_segmenter(method, rng=42)(r, ANG)
    two = make_segmenter(method, rng=42)(r, ANG)
    assert [ln.to_dict() for ln in one] == [ln.to_dict() for ln in two]


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize(
    "ranges",
    [
        np.full(541, np.nan),
        np.array([]),
        np.array([2.0]),
        np.array([2.0, 2.0]),
        np.full(541, 3.0),
        np.full(541, 0.01),
        np.full(541, 25.0),
        np.r_[np.full(300, 2.0), np.full(241, np.nan)],
    ],
    ids=["all-nan", "empty", "one", "two", "circle", "too-near", "too-far", "half"],
)
def test_degenerate_input_gives_valid_lines(method: str, ranges: np.ndarray) -> None:
    a = ANG[: ranges.shape[0]]
    for line in make_segmenter(method, rng=0)(ranges, a):
        _check_line(line)


@pytest.mark.parametrize("method", METHODS)
def test_duplicate_points_and_random_input(method: str) -> None:
    rng = np.random.default_rng(9)
    seg = make_segmenter(method, rng=0)
    dup = np.full(50, 0.3)
    for line in seg(np.full(50, 2.0), dup):  # every beam the same point
        _check_line(line)
    for _ in range(20):
        r = rng.uniform(0.0, 22.0, 541)
        r[rng.random(541) < 0.2] = np.nan
        for line in seg(r.astype(np.float32), ANG):
            _check_line(line)


def test_bad_input_raises_typed_errors() -> None:
    seg = make_segmenter()
    with pytest.raises(SegmenterError):
        seg(np.ones(10), np.ones(11))
    with pytest.raises(SegmenterError):
        seg(np.ones((2, 5)), np.ones((2, 5)))
    with pytest.raises(SegmenterError):
        seg(np.ones(3), np.array([0.0, np.nan, 1.0]))
    with pytest.raises(SegmenterError):
        make_segmenter("nope")
    with pytest.raises(SegmenterError):
        make_segmenter(d_maxx=0.1)
    with pytest.raises(SegmenterError):
        make_segmenter(eps=-1.0)


def test_geometry_cache_follows_new_angles() -> None:
    seg = make_segmenter(rng=0)
    a = ANG[(ANG > -0.7) & (ANG < 0.7)]
    r = cast([((3.0, -6.0), (3.0, 6.0))], a)
    assert seg(r, a)[0].rho == pytest.approx(3.0, abs=1e-6)
    b = a + 0.3  # the same ranges seen with other angles: a rotated wall
    ln = seg(r, b)[0]
    assert ln.rho == pytest.approx(3.0, abs=1e-6) and ln.alpha == pytest.approx(0.3, abs=1e-6)


@pytest.mark.parametrize("seed", range(8))
def test_doorframe_step_does_not_bend_the_walls(seed: int) -> None:
    # a 0.25 m step between two parallel walls (a door frame) seen at 1.5-2 m
    walls = [((0.0, -1.75), (1.1, -1.75)), ((1.1, -1.75), (1.1, -1.5)), ((1.1, -1.5), (7.0, -1.5))]
    r = cast(walls, ANG, sigma=0.012, seed=seed)
    lines = make_segmenter("hybrid", rng=seed)(r, ANG)
    directions = [0.0, math.pi / 2, 0.0]
    for ln in lines:
        if ln.length < 0.25:
            continue
        d = math.atan2(ln.end[1] - ln.start[1], ln.end[0] - ln.start[0]) % math.pi
        err = [abs(d - w) % math.pi for w in directions]
        assert min(min(e, math.pi - e) for e in err) < math.radians(3.0), ln
    long = [ln for ln in lines if ln.length > 1.0]
    assert sorted(ln.rho for ln in long) == pytest.approx([1.5, 1.75], abs=0.02)


def test_sparse_far_end_of_a_grazing_wall_extends_the_line() -> None:
    # beyond ~10 m the beams hit this wall more than a metre apart: isolated points, no run
    a = angles(0.5)
    r = cast([((1.0, -1.5), (19.0, -1.5))], a, sigma=0.012, seed=11)
    far = np.flatnonzero(np.nan_to_num(r * np.cos(a)) > 12.0)
    assert far.shape[0] >= 3
    lines = make_segmenter("hybrid", rng=0)(r, a)
    main = _main(lines)
    assert main.end[0] > 15.0 or main.start[0] > 15.0
    assert main.rho == pytest.approx(1.5, abs=0.02)


def test_outlier_at_the_end_of_a_run_is_trimmed() -> None:
    a = ANG[(ANG > -0.6) & (ANG < 0.6)]
    r = cast([((2.0, -3.0), (2.0, 3.0))], a, sigma=0.005, seed=12)
    r[-1] -= 0.12  # near enough to stay in the run, off the wall
    lines = make_segmenter("hybrid", rng=0)(r, a)
    assert len(lines) == 1
    assert lines[0].first_beam == 0 and lines[0].last_beam == a.shape[0] - 2


@pytest.mark.parametrize("method", METHODS)
def test_descending_angles_give_the_same_lines(method):
    """A scanner mounted upside down sends its beams in the other order: the same walls, the
    beam indices those of the arrays as given."""
    a = np.linspace(-3 * np.pi / 4, 3 * np.pi / 4, 541)
    room = [((4, -3), (4, 3)), ((4, 3), (-2, 3)), ((-2, 3), (-2, -3)), ((-2, -3), (4, -3))]
    r = cast(room, a, sigma=0.01, seed=1)
    up = make_segmenter(method)(r, a)
    down = make_segmenter(method)(r[::-1].copy(), a[::-1].copy())
    last = a.shape[0] - 1
    assert len(up) == len(down) >= 4
    assert [(ln.first_beam, ln.last_beam) for ln in up] == [
        (last - ln.last_beam, last - ln.first_beam) for ln in reversed(down)
    ]
    for u, d in zip(up, reversed(down), strict=True):
        assert d.first_beam <= d.last_beam
        assert np.allclose(u.start, d.end, atol=0.02) and np.allclose(u.end, d.start, atol=0.02)
    # rows() is what the call gives, field for field, in both orders
    for rr, aa, lines in ((r, a, up), (r[::-1].copy(), a[::-1].copy(), down)):
        rows = make_segmenter(method).rows(rr, aa)
        assert rows.rows.shape == (len(lines), 7) and rows.ints.dtype == np.int64
        assert [ln.to_dict() for ln in rows.lines()] == [ln.to_dict() for ln in lines]
