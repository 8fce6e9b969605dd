"""The hybrid's middle: RANSAC inside the split subsets, then lines from their inliers.

``_from_inliers`` has a fast path for inliers that come grouped in beam order (one RANSAC
round) and a general path for any order; both must give the same lines bit for bit.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from harness.bench.segment import scene_scans
from segmenter import make_segmenter
from segmenter.methods import HybridSegmenter
from segmenter.points import Points
from segmenter.ransac import ransac_groups

from .synth import angles, cast


def _ransac(
    seg: HybridSegmenter, r: np.ndarray, a: np.ndarray
) -> tuple[Points, np.ndarray, np.ndarray, np.ndarray]:
    """The hybrid's steps up to RANSAC: ``(points, eps, inliers, line_of)``."""
    pts = seg._points(r, a, seg.params.isolated_max)
    found = seg._ransac(pts, seg._rng(r), seg.params.eps, seg.params.d_max)
    assert found is not None
    eps, inliers, line_of = found
    return pts, eps, inliers, line_of


def _same(a: tuple[np.ndarray, ...], b: tuple[np.ndarray, ...]) -> bool:
    return all(u.shape == v.shape and np.array_equal(u, v) for u, v in zip(a, b, strict=True))


@pytest.mark.parametrize("n_beams", [271, 541, 1081])
def test_from_inliers_fast_path_equals_general_path(n_beams: int) -> None:
    seg = make_segmenter("hybrid", rng=0)
    assert isinstance(seg, HybridSegmenter)
    gen = np.random.default_rng(1)
    checked = 0
    for r, a in scene_scans(n_beams, 6, spurious=0.05):
        pts, eps, inliers, line_of = _ransac(seg, r, a)
        if line_of.shape[0] == 0:
            continue
        # permuted line numbers: not in beam order, so the general path (renumbering, ufunc.at)
        perm = gen.permutation(int(line_of.max()) + 1)
        for e in (eps, None):
            fast = seg._from_inliers(pts, inliers, line_of, e)
            general = seg._from_inliers(pts, inliers, perm[line_of], e)
            assert _same(fast, general)
        _, first, last = fast
        assert np.all(first[1:] > first[:-1]) and np.all(last >= first)
        checked += 1
    assert checked >= 4


def test_ransac_groups_finds_exact_lines_and_skips_small_groups() -> None:
    # two exact segments (groups 0 and 2) and a group of 3 points (below n_min)
    t = np.arange(10.0)
    x = np.concatenate((1.0 + 0.0 * t, [5.0, 6.0, 7.5], 2.0 + 0.1 * t))
    y = np.concatenate((t, [0.0, 3.0, 1.0], 10.0 - t))
    idx = np.arange(23)
    label = np.repeat(np.arange(3), [10, 3, 10])
    counts = np.array([10, 3, 10])
    offset = np.array([0, 10, 13])
    eps = np.full(23, 1e-6)
    rng = np.random.default_rng(0)
    inliers, line_of = ransac_groups(
        x, y, eps, idx, label, offset, counts, n_min=5, trials=4, rounds=3, rng=rng
    )
    assert inliers.tolist() == list(range(10)) + list(range(13, 23))
    assert line_of.tolist() == [0] * 10 + [1] * 10


def test_split_vertex_stays_in_one_line_only() -> None:
    ang = angles(0.5)
    r = cast([((3.0, -3.0), (3.0, 2.0)), ((3.0, 2.0), (-2.0, 2.0))], ang, sigma=0.005, seed=2)
    seg = make_segmenter("hybrid", rng=0)
    assert isinstance(seg, HybridSegmenter)
    pts, eps, inliers, line_of = _ransac(seg, r, ang)
    m, first, last = seg._from_inliers(pts, inliers, line_of, eps)
    assert m.shape[1] == 2
    assert np.unique(inliers).shape[0] < inliers.shape[0]  # RANSAC put a point in both walls
    # after: no point in both (the walls' point ranges are apart), none counted twice
    assert last[0] < first[1]
    assert m[0].sum() <= np.unique(inliers).shape[0]
    corner = math.atan2(2.0, 3.0)
    assert pts.theta[last[0]] <= corner + 0.01 and pts.theta[first[1]] >= corner - 0.01
