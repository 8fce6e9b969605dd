"""The hybrid's middle: RANSAC inside the split subsets, then lines from their inliers.

:func:`~segmenter.kernel.lines_of_inliers` numbers the lines in beam order whatever numbers it is
given, and keeps a split vertex in one line only.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from harness.bench.segment import scene_scans
from segmenter import make_segmenter
from segmenter.draws import new_state
from segmenter.kernel import P_CORNER_REACH, P_N_MIN, P_TRIALS, lines_of_inliers
from segmenter.methods import HybridSegmenter
from segmenter.points import Points, trim_run_ends
from segmenter.ransac import ransac_groups
from segmenter.split import split

from .synth import angles, cast


def _ransac(
    seg: HybridSegmenter, r: np.ndarray, a: np.ndarray
) -> tuple[Points, np.ndarray, np.ndarray, np.ndarray]:
    """The hybrid's steps up to RANSAC: ``(points, eps, inliers, line_of)``."""
    p = seg.params
    pts = seg._points(r, a, p.isolated_max)
    prm = seg._param_array(pts.step)
    n_min = int(prm[P_N_MIN])
    thr = p.d_max + p.d_max_per_m * pts.r
    rs, re = trim_run_ends(pts.x, pts.y, pts.run_start, pts.run_end, thr)
    s, e = split(pts.x, pts.y, thr, rs, re, True, n_min)
    eps = p.eps + p.eps_per_m * pts.r
    inliers, line_of = ransac_groups(
        pts.x, pts.y, eps, s, e, n_min, int(prm[P_TRIALS]), p.max_rounds, new_state(0)
    )
    return pts, eps, inliers, line_of


def _middle(
    seg: HybridSegmenter, pts: Points, inliers: np.ndarray, line_of: np.ndarray, eps: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    reach = float(seg._param_array(pts.step)[P_CORNER_REACH])
    return lines_of_inliers(pts.x, pts.y, pts.r, pts.theta, inliers, line_of, eps, reach, True)


@pytest.mark.parametrize("n_beams", [271, 541, 1081])
def test_lines_come_in_beam_order_whatever_their_numbers(n_beams: int) -> None:
    seg = make_segmenter("hybrid", rng=0)
    assert isinstance(seg, HybridSegmenter)
    gen = np.random.default_rng(1)
    checked = 0
    for r, a in scene_scans(n_beams, 6, spurious=0.05):
        pts, eps, inliers, line_of = _ransac(seg, r, a)
        if line_of.shape[0] == 0:
            continue
        perm = gen.permutation(int(line_of.max()) + 1)
        got = _middle(seg, pts, inliers, line_of, eps)
        permuted = _middle(seg, pts, inliers, perm[line_of], eps)
        assert all(np.array_equal(u, v) for u, v in zip(got, permuted, strict=True))
        _, first, last = got
        assert np.all(first[1:] > first[:-1]) and np.all(last >= first)
        checked += 1
    assert checked >= 4


def test_ransac_groups_finds_exact_lines_and_skips_small_groups() -> None:
    # two exact segments (groups 0 and 2) and a group of 3 points (below n_min)
    t = np.arange(10.0)
    x = np.concatenate((1.0 + 0.0 * t, [5.0, 6.0, 7.5], 2.0 + 0.1 * t))
    y = np.concatenate((t, [0.0, 3.0, 1.0], 10.0 - t))
    start = np.array([0, 10, 13])
    end = np.array([10, 13, 23])
    eps = np.full(23, 1e-6)
    inliers, line_of = ransac_groups(x, y, eps, start, end, 5, 4, 3, new_state(0))
    assert inliers.tolist() == list(range(10)) + list(range(13, 23))
    assert line_of.tolist() == [0] * 10 + [1] * 10


def test_split_vertex_stays_in_one_line_only() -> None:
    ang = angles(0.5)
    r = cast([((3.0, -3.0), (3.0, 2.0)), ((3.0, 2.0), (-2.0, 2.0))], ang, sigma=0.005, seed=2)
    seg = make_segmenter("hybrid", rng=0)
    assert isinstance(seg, HybridSegmenter)
    pts, eps, inliers, line_of = _ransac(seg, r, ang)
    m, first, last = _middle(seg, pts, inliers, line_of, eps)
    assert m.shape[0] == 2
    assert np.unique(inliers).shape[0] < inliers.shape[0]  # RANSAC put a point in both walls
    # after: no point in both (the walls' point ranges are apart), none counted twice
    assert last[0] < first[1]
    assert m[:, 0].sum() <= np.unique(inliers).shape[0]
    corner = math.atan2(2.0, 3.0)
    assert pts.theta[last[0]] <= corner + 0.01 and pts.theta[first[1]] >= corner - 0.01
