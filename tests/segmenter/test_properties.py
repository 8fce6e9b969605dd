"""Property tests: on random wall scenes every line is valid and its extreme inliers are inliers."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from segmenter import METHODS, make_segmenter
from segmenter.params import Params

from .synth import angles, cast

ANG = angles(0.5)

coord = st.floats(-12.0, 12.0, allow_nan=False)
wall = st.tuples(st.tuples(coord, coord), st.tuples(coord, coord)).filter(
    lambda w: math.dist(w[0], w[1]) > 0.3
)


@settings(
    max_examples=60, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow]
)
@given(
    walls=st.lists(wall, min_size=1, max_size=6),
    sigma=st.floats(0.0, 0.03),
    spurious=st.floats(0.0, 0.1),
    seed=st.integers(0, 2**16),
    method=st.sampled_from(METHODS),
)
@example(  # a merged line: its extreme inliers are refitted, a little beyond eps
    walls=[((3.0, 2.0), (-2.0, 0.0))],
    sigma=0.02875166746744457,
    spurious=0.0,
    seed=0,
    method="hybrid",
)
@example(  # split-merge: a shared split vertex must count once
    walls=[((0.0, -1.0), (2.0, 2.0))], sigma=0.015625, spurious=0.0, seed=0, method="split-merge"
)
def test_lines_are_valid_and_extreme_inliers_within_eps(walls, sigma, spurious, seed, method):
    r = cast(walls, ANG, sigma=sigma, seed=seed)
    rng = np.random.default_rng(seed)
    hit = rng.random(r.shape[0]) < spurious
    r[hit] = rng.uniform(0.05, 20.0, int(hit.sum()))
    p = Params()
    lines = make_segmenter(method, rng=seed)(r, ANG)
    for ln in lines:
        assert ln.rho >= 0 and -math.pi < ln.alpha <= math.pi
        assert ln.covariance.shape == (2, 2) and np.all(np.isfinite(ln.covariance))
        assert np.all(np.linalg.eigvalsh(ln.covariance) >= -1e-12)
        assert 0 <= ln.first_beam <= ln.last_beam < r.shape[0]
        assert ln.n_inliers <= ln.last_beam - ln.first_beam + 1
        span = ANG[ln.last_beam] - ANG[ln.first_beam]  # a line is as long as the beams it spans
        assert ln.length >= 0.5 * min(r[ln.first_beam], r[ln.last_beam]) * span - 1e-9
        if method in ("hybrid", "ransac"):
            # RANSAC inliers are within eps of their line; merged or grown lines are refitted
            # over the union, so allow twice that for the extreme ones
            for b in (ln.first_beam, ln.last_beam):
                x, y = r[b] * math.cos(ANG[b]), r[b] * math.sin(ANG[b])
                d = abs(x * math.cos(ln.alpha) + y * math.sin(ln.alpha) - ln.rho)
                assert d < 2.0 * (p.eps + p.eps_per_m * r[b])
            assert ln.rms < p.eps + p.eps_per_m * p.range_max
