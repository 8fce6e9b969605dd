"""The front of the segmenter: points and runs (cached breakpoint sines), run-end trim, split."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from segmenter import make_segmenter
from segmenter.points import GeometryCache, breaks, prepare, trim_run_ends
from segmenter.split import split

from .synth import angles, cast

LAM_DEG = 6.0
SIGMA = 0.03


def _scan(seed: int, step_deg: float) -> tuple[np.ndarray, np.ndarray]:
    """A room with holes (no echo, too near) and spikes: every kind of gap and isolated point."""
    a = angles(step_deg)
    walls = [((4.0, -6.0), (4.0, 6.0)), ((4.0, 6.0), (-5.0, 6.0)), ((1.5, -1.0), (1.7, -0.6))]
    r = cast(walls, a, sigma=0.01, seed=seed)
    rng = np.random.default_rng(seed)
    r[rng.random(a.shape[0]) < 0.08] = np.nan
    r[rng.random(a.shape[0]) < 0.04] = 0.01
    spike = rng.random(a.shape[0]) < 0.05
    r[spike] *= rng.uniform(0.3, 0.9, np.count_nonzero(spike))
    return r, a


def _prepare(r: np.ndarray, a: np.ndarray, cache: GeometryCache, isolated: int):
    return prepare(
        r,
        a,
        cache,
        range_min=0.05,
        range_max=20.0,
        gap_lambda_deg=LAM_DEG,
        gap_sigma=SIGMA,
        isolated_max=isolated,
    )


def _runs_of(brk: np.ndarray, n: int) -> tuple[list[int], list[int]]:
    cut = (np.flatnonzero(brk) + 1).tolist()
    return [0, *cut], [*cut, n]


@pytest.mark.parametrize("step", [0.25, 0.5, 1.0])
@pytest.mark.parametrize("seed", range(3))
@pytest.mark.parametrize("shuffle", [False, True])
def test_runs_follow_the_breakpoint_rule(step: float, seed: int, shuffle: bool) -> None:
    # the cached sines (monotonic angles) and the per-scan formula (shuffled angles) both cut
    # the runs exactly where breaks() on the points does
    r, a = _scan(seed, step)
    if shuffle:
        a = np.random.default_rng(seed).permutation(a)
    cache = GeometryCache()
    for isolated in (0, 1, 2):
        pts = _prepare(r, a, cache, isolated)
        if pts.x.shape[0] == 0:  # every point isolated (shuffled angles at a wide step)
            assert pts.run_start.shape[0] == 0 and pts.run_end.shape[0] == 0
            continue
        brk = breaks(pts.x, pts.y, pts.r, pts.theta, math.radians(LAM_DEG), SIGMA)
        start, end = _runs_of(brk, pts.x.shape[0])
        assert pts.run_start.tolist() == start and pts.run_end.tolist() == end
        lens = np.asarray(end) - np.asarray(start)
        if isolated:
            # no short run is left; every dropped point was in a short run of all valid beams
            everything = _prepare(r, a, GeometryCache(), 0)
            assert np.all(lens > isolated) or not lens.shape[0]
            dropped = np.setdiff1d(np.arange(pts.all_x.shape[0]), pts.pos)
            s, e = everything.run_start, everything.run_end
            short = np.flatnonzero(e - s <= isolated)
            in_short = np.concatenate([np.arange(s[k], e[k]) for k in short] or [[]])
            assert np.all(np.isin(dropped, in_short))
        assert np.array_equal(pts.beam, pts.all_beam[pts.pos])
        assert np.array_equal(pts.x, pts.all_x[pts.pos])


def test_geometry_cache_recomputes_only_for_new_angles() -> None:
    r, a = _scan(0, 0.5)
    cache = GeometryCache()
    first = _prepare(r, a, cache, 1)
    table = cache.gaps(math.radians(LAM_DEG))
    again = _prepare(r, a.copy(), cache, 1)  # a new array of the same angles
    assert cache.gaps(math.radians(LAM_DEG)) is table
    assert np.array_equal(first.x, again.x) and np.array_equal(first.run_end, again.run_end)
    _prepare(r, a + 0.01, cache, 1)
    assert cache.gaps(math.radians(LAM_DEG)) is not table


def test_lone_last_point_is_no_error_without_isolated_point_removal() -> None:
    # a single valid beam at the end of the scan is a run of one point; the run-end trim looks
    # one point past a run's start (it raised IndexError for this run before)
    a = angles(0.5)
    r = cast([((3.0, -6.0), (3.0, 6.0))], a, sigma=0.005, seed=3)
    r[-6:] = np.nan
    r[-1] = 1.0
    pts = _prepare(r, a, GeometryCache(), 0)
    assert pts.run_end[-1] - pts.run_start[-1] == 1
    rs, re = trim_run_ends(pts.x, pts.y, pts.run_start, pts.run_end, np.full(pts.x.shape[0], 0.05))
    assert rs[-1] == pts.run_start[-1] and re[-1] == pts.run_end[-1]
    lines = make_segmenter("hybrid", rng=0, isolated_max=0)(r, a)
    assert any(ln.rho == pytest.approx(3.0, abs=0.02) for ln in lines)


def _reference_split(x, y, thr, start, end, robust):
    """Recursive split, one edge at a time (the farthest qualifying points, ties included)."""
    out = []

    def edge(a: int, b: int) -> list[int]:  # vertices a < b; points a .. b
        nx, ny = y[a] - y[b], x[b] - x[a]
        inv = 1.0 / max(math.hypot(nx, ny), 1e-12)
        nx, ny = nx * inv, ny * inv
        c = nx * x[a] + ny * y[a]
        d = [x[i] * nx + y[i] * ny - c for i in range(a, b)]
        pos = [v > thr[a + j] for j, v in enumerate(d)]
        neg = [v < -thr[a + j] for j, v in enumerate(d)]
        if robust:
            q = [False] * len(d)
            for j in range(len(d) - 1):
                if (pos[j] and pos[j + 1]) or (neg[j] and neg[j + 1]):
                    q[j] = q[j + 1] = True
        else:
            q = [p or m for p, m in zip(pos, neg, strict=True)]
        if not any(q):
            return [a, b]
        best = max(abs(v) for v, ok in zip(d, q, strict=True) if ok)
        cut = [a + j for j, v in enumerate(d) if q[j] and abs(v) == best]
        verts = [a, *cut, b]
        res = [a]
        for u, w in itertools.pairwise(verts):
            res.extend(edge(u, w)[1:])
        return res

    for s, e in zip(start.tolist(), end.tolist(), strict=True):
        v = edge(s, e - 1) if e - s > 1 else [s, s]
        out.extend((u, w + 1) for u, w in itertools.pairwise(v))
    return out


@pytest.mark.parametrize("robust", [True, False])
@pytest.mark.parametrize("seed", range(4))
def test_split_matches_a_recursive_reference(robust: bool, seed: int) -> None:
    r, a = _scan(seed, 0.5)
    pts = _prepare(r, a, GeometryCache(), 1)
    thr = 0.05 + 0.002 * pts.r
    rs, re = trim_run_ends(pts.x, pts.y, pts.run_start, pts.run_end, thr)
    long = (re - rs) >= 2
    s, e = split(pts.x, pts.y, thr, rs, re, robust, 2)
    ref = _reference_split(pts.x, pts.y, thr, rs[long], re[long], robust)
    assert list(zip(s.tolist(), e.tolist(), strict=True)) == ref
    # pieces shorter than n_min are left out
    s8, e8 = split(pts.x, pts.y, thr, rs, re, robust, 8)
    want = [(u, w) for u, w in ref if w - u >= 8]
    assert list(zip(s8.tolist(), e8.tolist(), strict=True)) == want


def test_run_end_trim_judges_the_end_by_a_fit_not_by_one_noisy_neighbour() -> None:
    # a wall's last return is a mixed pixel 11 cm behind it and the one before it is 3.5 cm
    # off (3 sigma of the noise): the line through that neighbour and a point 4 beams inside
    # tilts toward the mixed pixel and let it stay (then the split cut the wall in the middle,
    # in some scans of a static capture and not in others); the wall's fit drops it
    t = np.linspace(-0.46, -0.04, 75)
    off = 0.012 * np.sin(np.arange(75) * 2.1)  # +-12 mm, deterministic
    off[-2] = 0.035
    off[-1] = 0.11
    x, y = t, -0.92 - off
    thr = np.full(75, 0.052)
    reach = 12  # trim_reach 8 at 0.5 deg scaled to a TiM's 1/3 deg
    rs, re = trim_run_ends(x, y, np.array([0]), np.array([75]), thr, reach)
    assert (rs[0], re[0]) == (0, 74)
    # an end 3.5 cm off stays (within the tolerance)
    rs, re = trim_run_ends(x[:74], y[:74], np.array([0]), np.array([74]), thr, reach)
    assert (rs[0], re[0]) == (0, 74)
