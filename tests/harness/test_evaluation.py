"""The matching rule and metrics of issue 7, edge by edge."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from harness.evaluation import (
    MatchRule,
    Tally,
    aggregate,
    evaluate_scan,
    match_lines,
    point_distances,
)
from segmenter.errors import SegmenterError
from segmenter.line import Line

STEP = math.radians(0.5)
RULE = MatchRule()


@dataclass(frozen=True)
class Truth:
    start: tuple[float, float]
    end: tuple[float, float]
    n_beams: int = 50


def line(start, end, first=0, last=0, n_inliers=None) -> Line:
    """A real segmenter Line through ``start`` and ``end``."""
    (x0, y0), (x1, y1) = start, end
    alpha = math.atan2(x1 - x0, -(y1 - y0))  # normal of the direction
    rho = x0 * math.cos(alpha) + y0 * math.sin(alpha)
    if rho < 0:
        rho, alpha = -rho, alpha + math.pi
    alpha = math.atan2(math.sin(alpha), math.cos(alpha))
    n = last - first + 1 if n_inliers is None else n_inliers
    return Line((x0, y0), (x1, y1), rho, alpha, np.zeros((2, 2)), n, 0.0, first, last)


def rotated(t: Truth, deg: float, shift: float = 0.0) -> tuple:
    """Endpoints of ``t`` turned by ``deg`` about its midpoint and moved ``shift`` m along its
    normal."""
    s, e = np.array(t.start), np.array(t.end)
    m = (s + e) / 2
    u = (e - s) / np.linalg.norm(e - s)
    n = np.array([-u[1], u[0]])
    a = math.radians(deg)
    rot = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
    p, q = m + rot @ (s - m) + shift * n, m + rot @ (e - m) + shift * n
    return tuple(p), tuple(q)


def score(lines, truths, step=STEP, rule=RULE):
    ranges = np.full(10, np.nan)
    angles = np.arange(10) * step
    return evaluate_scan(lines, truths, ranges, angles, rule=rule)


T = Truth((2.0, -0.5), (2.0, 0.5))  # 1 m wall, 2 m ahead


def test_min_beams_scale_with_the_step_and_never_go_under_6():
    assert RULE.min_beams(math.radians(1.0)) == 6
    assert RULE.min_beams(math.radians(0.5)) == 8
    assert RULE.min_beams(math.radians(0.25)) == 16
    assert RULE.min_beams(-math.radians(0.5)) == 8
    with pytest.raises(SegmenterError):
        RULE.min_beams(0.0)


def test_expected_needs_beams_and_length():
    assert RULE.is_expected(Truth((0, 0), (0.4, 0), 8), STEP)
    assert not RULE.is_expected(Truth((0, 0), (0.4, 0), 7), STEP)
    assert not RULE.is_expected(Truth((0, 0), (0.399, 0), 30), STEP)
    assert not RULE.is_expected(Truth((0, 0), (1, 0), 15), math.radians(0.25))
    assert RULE.is_expected(Truth((0, 0), (1, 0), 6), math.radians(1.0))


@pytest.mark.parametrize("deg, ok", [(2.9, True), (-2.9, True), (3.1, False), (-3.1, False)])
def test_direction_tolerance_is_3_deg(deg, ok):
    # turned about the midpoint: endpoints move 0.5 * sin(3 deg) = 2.6 cm, inside 6 cm
    s = score([line(*rotated(T, deg))], [T])
    assert len(s.matches) == ok
    if ok:
        assert s.matches[0].angle_error_deg == pytest.approx(abs(deg))


@pytest.mark.parametrize("shift, ok", [(0.059, True), (-0.059, True), (0.061, False)])
def test_endpoints_within_6_cm_of_the_true_line(shift, ok):
    s = score([line(*rotated(T, 0.0, shift))], [T])
    assert len(s.matches) == ok
    if ok:
        assert s.matches[0].offset_error == pytest.approx(abs(shift))


def test_both_endpoints_must_be_near_the_infinite_line():
    # one endpoint 2 cm off, the other 6.5 cm: 1.3 deg apart only, but no match
    s = score([line((2.02, -0.5), (2.065, 0.5))], [T])
    assert s.matches == ()
    # the true line is infinite: a segment beyond the true ends but on its line still overlaps
    s = score([line((2.0, 0.1), (2.0, 3.0))], [T])
    assert len(s.matches) == 0  # overlap 0.4 of the true segment
    s = score([line((2.0, -0.1), (2.0, 3.0))], [T])
    assert len(s.matches) == 1 and s.matches[0].overlap == pytest.approx(0.6)


@pytest.mark.parametrize("frac, ok", [(0.51, True), (0.5, True), (0.49, False)])
def test_overlap_of_half_the_true_segment(frac, ok):
    s = score([line((2.0, -0.5), (2.0, -0.5 + frac))], [T])
    assert len(s.matches) == ok


def test_overlap_is_measured_along_the_true_segment():
    # extracted reversed and longer than the truth on both sides: overlap is all of the truth
    (m,) = score([line((2.0, 0.9), (2.0, -0.9))], [T]).matches
    assert m.overlap == pytest.approx(1.0)


def test_matching_is_one_to_one_and_greedy_by_overlap():
    a = line((2.0, -0.5), (2.0, 0.4))  # 0.9 of T
    b = line((2.0, -0.5), (2.0, 0.2))  # 0.7 of T
    s = score([b, a], [T])
    assert [(m.line, m.truth) for m in s.matches] == [(1, 0)]
    assert s.false_positives == (0,)
    tally = s.tally()
    assert tally.true_pos == 1.0 and tally.false_pos == 0.5

    # one line over two collinear pieces: it takes the piece it covers most (by fraction)
    t1 = Truth((2.0, -0.5), (2.0, 0.5))
    t2 = Truth((2.0, 0.6), (2.0, 2.6))
    wide = line((2.0, -0.5), (2.0, 1.8))  # all of t1, 0.6 of t2
    s = score([wide], [t2, t1])
    assert [(m.line, m.truth) for m in s.matches] == [(0, 1)]
    assert s.missed == (0,)
    # greedy, not optimal: the best pair first even if it leaves another line without a match
    c = line((2.0, 0.8), (2.0, 2.3))  # 0.75 of t2 only
    s = match_lines([wide, c], [t1, t2])
    assert {(m.line, m.truth) for m in s} == {(0, 0), (1, 1)}


def test_short_extracted_segments_are_not_counted():
    short = line((3.0, 0.0), (3.0, 0.249))
    enough = line((3.0, 0.0), (3.0, 0.25))
    s = score([short, enough], [T])
    assert s.short == (0,) and s.counted == (1,)
    assert s.tally().extracted == 1 and s.tally().false_pos == 1.0
    # a short segment does not match either, even on a true segment
    s = score([line((2.0, -0.5), (2.0, -0.26))], [Truth((2.0, -0.5), (2.0, -0.1), 40)])
    assert s.matches == () and s.counted == ()


def test_segments_on_minor_wall_pieces_are_not_false_positives():
    sparse = Truth((4.0, 0.0), (4.0, 1.0), n_beams=7)  # too sparse at 0.5 deg
    tiny = Truth((5.0, 0.0), (5.0, 0.35), n_beams=40)  # too short
    on_sparse = line((4.01, 0.05), (4.0, 0.9))
    on_tiny = line((5.0, 0.0), (5.0, 0.3))
    nowhere = line((6.0, 0.0), (6.0, 1.0))
    s = score([on_sparse, on_tiny, nowhere], [sparse, tiny])
    assert s.expected == ()
    assert s.ignored == (0, 1) and s.counted == (2,)
    assert s.false_positives == (2,)
    # a wall seen between chair legs: several short pieces that together carry the line
    pieces = [Truth((7.0, y), (7.0, y + 0.3), 10) for y in (0.0, 0.4, 0.8)]
    s = score([line((7.0, 0.0), (7.0, 1.1))], pieces)
    assert s.ignored == (0,)
    # but not a line that mostly lies off those pieces
    s = score([line((7.0, 0.0), (7.0, 2.0))], pieces[:2])
    assert s.ignored == () and s.false_positives == (0,)


def test_paper_metric_is_the_mean_distance_of_inliers_to_their_line():
    # a wall at x = 2: beams at known offsets from it, one spurious return, one no-echo
    angles = np.radians(np.linspace(-10, 10, 11))
    offsets = np.array([0.01, -0.02, 0.0, 0.03, -0.01, 0.0, 0.02, -1.0, 0.01, 0.0, 0.0])
    ranges = (2.0 + offsets) / np.cos(angles)
    ranges[9] = np.nan
    ln = line((2.0, -0.35), (2.0, 0.35), first=0, last=10, n_inliers=9)
    total, n = point_distances([ln], ranges, angles)
    assert n == 9  # 10 valid beams, the farthest (the spurious one) is not an inlier
    assert total == pytest.approx(0.10)
    everything = line((2.0, -0.35), (2.0, 0.35), first=0, last=10, n_inliers=99)
    assert point_distances([everything], ranges, angles) == (pytest.approx(1.10), 10)
    with pytest.raises(SegmenterError):
        point_distances([line((2, 0), (2, 1), first=5, last=11)], ranges, angles)


def test_tallies_sum_counts_not_ratios():
    a = Tally(scans=1, expected=10, extracted=10, matched=10, seconds=0.002)
    b = Tally(scans=1, expected=1, extracted=2, matched=0, seconds=0.004)
    total = a + b
    assert total.true_pos == pytest.approx(10 / 11)  # not (1.0 + 0.0) / 2
    assert total.false_pos == pytest.approx(2 / 12)
    assert total.ms_per_scan == pytest.approx(3.0)
    sums = aggregate([(("hybrid", 541), a), (("hybrid", 541), b), (("split", 541), b)])
    assert sums[("hybrid", 541)] == total
    assert sums[("split", 541)].true_pos == 0.0
    d = Tally().to_dict()
    assert d["true_pos"] is None and d["false_pos"] == 0.0 and d["scans"] == 0


def test_bad_input_is_a_typed_error():
    with pytest.raises(SegmenterError):
        evaluate_scan([], [], np.zeros(3), np.zeros(4))
    with pytest.raises(SegmenterError):
        MatchRule(dist_tol=-0.01)
    with pytest.raises(SegmenterError):
        MatchRule(min_overlap=0.0)


def test_an_oracle_segmenter_scores_perfectly_on_a_synthetic_scan():
    from fakesensor.scene import (
        BeamGeometry,
        MeasurementModel,
        SceneSimulator,
        builtin_scene,
    )

    sim = SceneSimulator(
        builtin_scene("lab"),
        BeamGeometry.lms100(0.5),
        MeasurementModel(spurious_ratio=0.05),
        seed=4,
    )
    for index in (0, 500):
        scan = sim.scan(index)
        lines = [line(t.start, t.end, t.first_beam, t.last_beam, t.n_beams) for t in scan.truth]
        s = evaluate_scan(lines, scan.truth, scan.ranges, scan.angles)
        tally = s.tally()
        assert tally.expected >= 3
        assert tally.true_pos == 1.0 and tally.false_pos == 0.0
        assert tally.angle_error_deg < 1e-6 and tally.offset_error < 1e-9
        # inlier points: noise of 12 mm, mean |N(0, s)| = 0.8 s, fewer if outliers slip in
        assert 0.005 < tally.paper_metric < 0.015


def _moved(p, angle, dx, dy):
    c, s = math.cos(angle), math.sin(angle)
    return (c * p[0] - s * p[1] + dx, s * p[0] + c * p[1] + dy)


_coord = st.floats(-10, 10, allow_nan=False, allow_infinity=False)


@settings(max_examples=60, deadline=None, derandomize=True, database=None)
@given(
    st.lists(st.tuples(_coord, _coord, _coord, _coord), min_size=1, max_size=5),
    st.lists(
        st.tuples(
            st.floats(-0.08, 0.08),
            st.floats(-0.08, 0.08),
            st.floats(-0.6, 0.6),
            st.floats(-0.6, 0.6),
        ),
        min_size=1,
        max_size=5,
    ),
    st.floats(-math.pi, math.pi),
    _coord,
    _coord,
)
def test_matching_does_not_depend_on_the_frame(walls, noise, angle, dx, dy):
    """Turning and moving the whole scene (lines and truths together) changes no match."""
    truths = [
        Truth((x0, y0), (x1, y1)) for x0, y0, x1, y1 in walls if math.hypot(x1 - x0, y1 - y0) > 0.5
    ]
    lines = []
    for t, (a, b, c, d) in zip(truths, noise, strict=False):
        lines.append(line((t.start[0] + a, t.start[1] + c), (t.end[0] + b, t.end[1] + d)))
    s1 = score(lines, truths)
    moved_truths = [
        Truth(_moved(t.start, angle, dx, dy), _moved(t.end, angle, dx, dy)) for t in truths
    ]
    moved_lines = [
        line(_moved(ln.start, angle, dx, dy), _moved(ln.end, angle, dx, dy)) for ln in lines
    ]
    s2 = score(moved_lines, moved_truths)
    # tolerances are inclusive: a pair right at a threshold may flip by rounding
    assume(
        not any(
            _near_threshold(ln, t) or _near_threshold(ml, mt)
            for ln, ml in zip(lines, moved_lines, strict=True)
            for t, mt in zip(truths, moved_truths, strict=True)
        )
    )
    m1s = sorted(s1.matches, key=lambda m: m.line)
    m2s = sorted(s2.matches, key=lambda m: m.line)
    assert [(m.line, m.truth) for m in m1s] == [(m.line, m.truth) for m in m2s]
    for m1, m2 in zip(m1s, m2s, strict=True):
        assert m1.overlap == pytest.approx(m2.overlap, abs=1e-6)
        assert m1.angle_error_deg == pytest.approx(m2.angle_error_deg, abs=1e-4)
    assert s1.ignored == s2.ignored and s1.counted == s2.counted


def _near_threshold(ln, t) -> bool:
    loose = MatchRule(angle_tol_deg=3.001, dist_tol=0.06001, min_overlap=0.4999)
    tight = MatchRule(angle_tol_deg=2.999, dist_tol=0.05999, min_overlap=0.5001)
    if bool(match_lines([ln], [t], loose)) != bool(match_lines([ln], [t], tight)):
        return True
    length = math.hypot(ln.end[0] - ln.start[0], ln.end[1] - ln.start[1])
    return abs(length - RULE.min_extracted_length) < 1e-6
