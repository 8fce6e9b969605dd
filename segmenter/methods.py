"""The segmenters: the hybrid (robust split + RANSAC + merge) and the three baselines.

All share one API: ``segmenter(ranges, angles) -> list[Line]`` with ``ranges`` ``(N,)`` m (NaN =
no echo) and ``angles`` ``(N,)`` rad in the sensor frame; ``segmenter.rows(ranges, angles)`` gives
the same lines as the kernels' arrays (:class:`~segmenter.line.LineRows`), without an object per
line.

The hybrid, step by step (one compiled call per scan, :func:`~segmenter.kernel.hybrid_scan`;
parameters in :class:`~segmenter.params.Params`):

0. the scan's range noise sigma (MAD of second differences of ranges in runs): ``eps`` and
   ``d_max`` are at least ``noise_eps`` / ``noise_d_max`` times it;
1. valid beams to points; runs of consecutive valid beams, cut where the gap exceeds the
   adaptive breakpoint distance (grows with range and beam spacing, ``gap_lambda_deg``);
   lone points between two runs (spurious returns, mixed pixels at depth edges) are dropped and
   the runs rejoined; runs of two or more points stay (real occluders: posts, chair legs);
2. a point at a run's end that is off the run's line is trimmed;
3. recursive split at the point farthest from the chord, robust: only where at least two
   adjacent points on the same side exceed ``d_max + d_max_per_m * r``;
4. RANSAC inside each split subset (``m = log(1 - s) / log(1 - (1 - e)^2)`` pairs drawn from
   a stream seeded by the base seed and the scan's own beams), lines of at least ``n_min``
   inliers within ``eps + eps_per_m * r``, refitted by total least squares, removed, repeated;
5. corners settled (points go to the line on their side of the intersection), a split vertex
   kept only in the nearer line;
6. merge of beam-order neighbours across small gaps (chi-square on ``(rho, alpha)``), never
   across an occluder;
7. lines grown over isolated points that continue them (far ends of grazing walls), past up to
   ``extend_skip`` returns in front of them;
8. consolidation (:mod:`~segmenter.consolidate`): lines that are one surface merged;
9. steps (:mod:`~segmenter.steps`): a line across two parallel surfaces a step apart (a door
   recess seen obliquely) split in two, when one of the pieces can be a line;
10. total least squares fit, endpoints the projections of the extreme inliers; lines dropped
    when sparse among the beams they span, met by every beam at less than ``min_grazing_deg``,
    shorter than ``min_length`` or bowed like an arc; last, a line whose points the others
    already explain (:mod:`~segmenter.explained`: a bridge drawn across a shallow corner or
    a step, sharing beams with both surfaces).
"""

from __future__ import annotations

import math
import time
from typing import Protocol

import numpy as np

from .draws import scan_hash
from .errors import SegmenterError
from .kernel import (
    P_MERGE_GAP_BEAMS,
    P_N_MIN,
    hybrid_scan,
    line_rows,
    lines_of_inliers,
    param_array,
    split_scan,
)
from .line import Line, LineRows
from .params import Params, ransac_trials, scaled_count
from .points import Geometry, GeometryCache, Points, breaks, check_input, prepare
from .ransac import sequential_ransac

METHODS: tuple[str, ...] = ("hybrid", "split", "split-merge", "ransac")

#: What a kernel call takes: ``(ranges, geometry, prm)``.
KernelArgs = tuple[np.ndarray, Geometry, np.ndarray]


class Segmenter(Protocol):
    """``(ranges (N,) m, angles (N,) rad) -> list[Line]``."""

    def __call__(self, ranges: np.ndarray, angles: np.ndarray) -> list[Line]: ...

    def rows(self, ranges: np.ndarray, angles: np.ndarray) -> LineRows: ...


def scan_seed(ranges: np.ndarray) -> int:
    """A 32-bit seed from a scan's own beams (:func:`~segmenter.draws.scan_hash`): ``ranges``
    ``(N,)`` m quantised to mm, so that float32 or float64 copies of one scan agree."""
    return scan_hash(np.ascontiguousarray(ranges, dtype=np.float64))


class _Base:
    """Shared state: parameters, base seed, per-geometry trig cache.

    Every call draws its RANSAC samples from a stream seeded by ``(seed, scan_seed(ranges))``
    (:func:`~segmenter.draws.scan_state`):
    a scan's lines depend on that scan and the base seed only, not on the scans before it, the
    thread or the process."""

    method = ""

    def __init__(self, params: Params, seed: int) -> None:
        self.params = params
        self.seed = seed
        self._cache = GeometryCache()
        self._lam = math.radians(params.gap_lambda_deg)
        self._prm: dict[float, np.ndarray] = {}

    def __repr__(self) -> str:
        return f"make_segmenter({self.method!r}, seed={self.seed}, params={self.params!r})"

    def __call__(self, ranges: np.ndarray, angles: np.ndarray) -> list[Line]:
        """Lines of one scan: ``ranges`` ``(N,)`` m (NaN = no echo), ``angles`` ``(N,)`` rad,
        ascending or descending (a scanner mounted upside down); beam indices refer to the
        arrays as given."""
        return self.rows(ranges, angles).lines()

    def rows(self, ranges: np.ndarray, angles: np.ndarray) -> LineRows:
        """The lines of :meth:`__call__` as the kernels' arrays."""
        ranges, angles = check_input(ranges, angles)
        n = angles.shape[0]
        if n < 2 or not angles[0] > angles[n - 1]:
            return self._segment(ranges, angles)
        return self._segment(ranges[::-1], angles[::-1]).reversed(n)

    def _segment(self, ranges: np.ndarray, angles: np.ndarray) -> LineRows:
        raise NotImplementedError

    def _rng(self, ranges: np.ndarray) -> np.random.Generator:
        """The numpy generator of this scan's draws (the ransac baseline)."""
        return np.random.default_rng((self.seed, scan_seed(ranges)))

    def _param_array(self, step: float) -> np.ndarray:
        """The kernel's parameters for the beam step ``step`` (rad; counts scaled), cached."""
        got = self._prm.get(step)
        if got is None:
            p = self.params
            got = param_array(
                p,
                scaled_count(p.n_min, step, p.n_min_floor),
                scaled_count(p.merge_gap_beams, step, 1),
                ransac_trials(p.s, p.e),
                scaled_count(p.trim_reach, step, 4),
            )
            self._prm[step] = got
        return got

    def _kernel_args(self, ranges: np.ndarray, angles: np.ndarray) -> KernelArgs:
        """The scan (checked) with its geometry's constants, as the kernels take them."""
        geo, step = self._cache.geometry(angles, self._lam)
        prm = self._param_array(step)
        return np.ascontiguousarray(ranges, dtype=np.float64), geo, prm

    def _points(self, ranges: np.ndarray, angles: np.ndarray, isolated: int) -> Points:
        p = self.params
        return prepare(
            ranges,
            angles,
            self._cache,
            range_min=p.range_min,
            range_max=p.range_max,
            gap_lambda_deg=p.gap_lambda_deg,
            gap_sigma=p.gap_sigma,
            isolated_max=isolated,
        )


class HybridSegmenter(_Base):
    """The paper's split + RANSAC made robust (see the module docstring for the steps)."""

    method = "hybrid"

    def _segment(self, ranges: np.ndarray, angles: np.ndarray) -> LineRows:
        # the stream takes the base seed modulo 2**32 (draws.scan_state); any int >= 0 is fine
        return LineRows(*hybrid_scan(*self._kernel_args(ranges, angles), self.seed & 0xFFFFFFFF))


class SplitSegmenter(_Base):
    """Pure recursive split (the paper's comparison): every subset is fitted as one line."""

    method = "split"
    merge = False

    def _segment(self, ranges: np.ndarray, angles: np.ndarray) -> LineRows:
        return LineRows(*split_scan(*self._kernel_args(ranges, angles), self.merge))


class SplitMergeSegmenter(SplitSegmenter):
    """Classic split-and-merge: lone outliers dropped, the pure split, then neighbouring
    collinear lines merged."""

    method = "split-merge"
    merge = True


class RansacSegmenter(_Base):
    """Sequential RANSAC over the whole scan, pairs drawn locally, contiguous pieces kept."""

    method = "ransac"

    def _segment(self, ranges: np.ndarray, angles: np.ndarray) -> LineRows:
        p = self.params
        pts = self._points(ranges, angles, 0)
        prm = self._param_array(pts.step)
        n_min = int(prm[P_N_MIN])
        if pts.x.shape[0] < n_min or pts.x.shape[0] == 0:
            return LineRows.empty()
        eps = p.eps + p.eps_per_m * pts.r
        gap_beams = int(prm[P_MERGE_GAP_BEAMS])

        def piece_breaks(c: np.ndarray) -> np.ndarray:
            b = breaks(pts.x[c], pts.y[c], pts.r[c], pts.theta[c], self._lam, p.gap_sigma)
            return b | (np.diff(c) > gap_beams + 1)

        inliers, line_of = sequential_ransac(
            pts.x,
            pts.y,
            eps,
            piece_breaks,
            n_min=n_min,
            trials=ransac_trials(p.s, p.e_scan),
            window=2 * n_min,
            rng=self._rng(ranges),
        )
        m, first, last = lines_of_inliers(
            pts.x, pts.y, pts.r, pts.theta, inliers, line_of, eps, 0.0, False
        )
        valid = (pts.all_x, pts.all_y, pts.all_r, pts.all_theta, pts.all_beam)  # PointArrays
        return LineRows(*line_rows((m, pts.pos[first], pts.pos[last]), valid, prm, 0.0))


_CLASSES: dict[str, type[_Base]] = {
    "hybrid": HybridSegmenter,
    "split": SplitSegmenter,
    "split-merge": SplitMergeSegmenter,
    "ransac": RansacSegmenter,
}


def make_segmenter(
    method: str = "hybrid",
    *,
    seed: int = 0,
    rng: np.random.Generator | int | None = None,
    **params: object,
) -> Segmenter:
    """A segmenter by method name (one of :data:`METHODS`).

    ``seed`` (int >= 0) is the base seed of the RANSAC draws; each scan's draws are seeded by the
    base seed and the scan's own beams, so the same scan gives the same lines wherever and
    whenever it is segmented. ``rng`` is the older spelling: an int is the base seed, a Generator
    gives one. ``params`` override :class:`~segmenter.params.Params` fields.
    """
    cls = _CLASSES.get(method)
    if cls is None:
        raise SegmenterError(f"unknown method {method!r}; choose one of {', '.join(METHODS)}")
    if isinstance(rng, np.random.Generator):
        seed = int(rng.integers(0, 2**32))
    elif rng is not None:
        seed = rng
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise SegmenterError(f"seed must be an int >= 0, got {seed!r}")
    return cls(Params.from_kwargs(**params), int(seed))


def warm(methods: tuple[str, ...] = ("hybrid",)) -> float:
    """Compile (or load from numba's cache) the kernels of ``methods`` by segmenting one
    synthetic scan with a throw-away segmenter of each; returns the seconds it took.

    Call it before the first real scan (``scanseg serve`` does, before the sensor is asked for
    scans): the first call of a kernel in a process costs about half a second with a warm cache
    and tens of seconds without.
    """
    t0 = time.perf_counter()
    angles = np.radians(np.arange(-135.0, 135.25, 0.5))
    # a 4 m x 6 m room around the sensor, with a doorway-like hole
    c, s = np.cos(angles), np.sin(angles)
    with np.errstate(divide="ignore"):
        t = np.stack((2.0 / np.abs(c), 3.0 / np.abs(s)))
    ranges = t.min(axis=0)
    ranges[100:110] = np.nan
    for method in methods:
        make_segmenter(method)(ranges, angles)
    return time.perf_counter() - t0
