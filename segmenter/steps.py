"""Steps: a final line drawn across two parallel surfaces a few centimetres apart is split in two.

A wall with a recess (a door set back 10-15 cm, a niche, a pilaster) seen at an oblique angle
gives two short runs of points on parallel lines with a small range jump between them, too small
for the runs' breakpoint and, on few beams, too small for the split: one line comes out across
both, a few degrees off each surface and fitting neither. Each final line is tested for such a
step: its points within ``eps`` of it, in beam order, are cut at the place where two lines fit
them best (each piece at least :data:`MIN_PIECE` points), and the line becomes the two pieces
when

- the two lines explain the points significantly better than one: the drop of the residual sum
  of squares over the scan's range noise projected on the line's normal (``sigma |cos(theta -
  alpha)|`` rms over the points, ``sigma_min`` at least) is a chi-square with 2 degrees of freedom
  for a straight surface, so its tail is ``exp(-drop / 2)``; times the number of places tried
  (Bonferroni) it must be under ``alpha``;
- the one line's rms is over ``rms_ratio`` times the pooled rms of the two (``sigma_min`` at
  least): the consolidation's test before it merges two lines fails, so it would not have joined
  the pieces either (a long wall with a slight bow stays one line); and over ``rms_ratio`` times
  that projected noise (with ``n - 2`` degrees of freedom): a line that fits as well as the noise
  allows is no step;
- the two pieces are parallel by the consolidation's direction test (at most ``max_angle``
  apart or, when wider, three sigma of the difference, the alpha variances widened by the
  ``sigma_alpha`` floor): a step, not a bend. A line over a bent or rounded object stays as it
  is; the curve and length tests judge it;
- and at least one piece can be an output line (``n_min`` points, ``min_length`` m long): the
  test chooses between one line and two, never between a line and none. When both pieces are
  too small (a 0.7 m stepped cabinet front seen as two 0.3 m faces) the one line is what the
  scan resolves; the other piece, when too small, is dropped later with every short line.

Tried on the tuning set (issue 19): this test takes long_corridor at 271 beams / 5 % spurious
from FalsePos 0.082 to 0.054; without the last condition it reaches 0.03, but it then drops a
persistent line of the LMS511 capture (lines per scan 4.99 -> 4.27 with no parallel test, 4.95
with it). Pieces of 3 points each side instead of :data:`MIN_PIECE` gave the same tuning
figures and trimmed a ragged 4-point end off a short line of the TiM example in 4 scans
(persistence 0.917 -> 0.916). (Compiled kernel piece.)
"""

from __future__ import annotations

import math

import numpy as np

from scanseg.jit import kernel

from .consolidate import T_MAX_ANGLE, T_RMS_RATIO, T_SIGMA_ALPHA, T_SIGMA_MIN, parallel
from .fit import LineArrays, add_point, fit_row, rss_of
from .merge import fit5

#: points on each side of a step at least: a direction with 3 residual degrees of freedom; fewer
#: cut ragged ends off lines (see the module docstring)
MIN_PIECE = 5


@kernel
def _stands(
    m: np.ndarray, x: np.ndarray, y: np.ndarray, f: int, e: int, n_min: float, min_length: float
) -> bool:
    """Whether a piece of moments ``m`` from point ``f`` to ``e`` has ``n_min`` points and is
    ``min_length`` m long (its end points projected on its fit, as the output lines are)."""
    if m[0] < n_min:
        return False
    c, s, _, _, _, _, _, _ = fit_row(m)
    # along the line (-s, c): the projections' distance
    return abs((y[e] - y[f]) * c - (x[e] - x[f]) * s) >= min_length


@kernel
def _near(
    line: np.ndarray,
    f: int,
    e: int,
    x: np.ndarray,
    y: np.ndarray,
    r: np.ndarray,
    eps: float,
    eps_per_m: float,
    idx: np.ndarray,
    acc: np.ndarray,
) -> tuple[int, float]:
    """The points ``f..e`` within ``eps + eps_per_m * r`` m of the fit of moments ``line``:
    their indices into ``idx``, their moments into ``acc`` ``(6,)``; returns their count and
    the sum over them of the squared cosine between beam and line normal."""
    c, s, rho, _, _, _, _, _ = fit_row(line)
    acc[:] = 0.0
    n = 0
    cos2 = 0.0
    for p in range(f, e + 1):
        along_normal = x[p] * c + y[p] * s  # = r cos(theta - alpha)
        if abs(along_normal - rho) <= eps + eps_per_m * r[p]:
            idx[n] = p
            n += 1
            add_point(acc, x[p], y[p], 1.0)
            cn = along_normal / r[p]  # the beam's direction on the normal
            cos2 += cn * cn
    return n, cos2


@kernel
def _pieces(
    idx: np.ndarray, n: int, cut: int, x: np.ndarray, y: np.ndarray, a: np.ndarray, b: np.ndarray
) -> None:
    """Moments of the points ``idx[:cut]`` into ``a`` and of ``idx[cut:n]`` into ``b``."""
    a[:] = 0.0
    b[:] = 0.0
    for j in range(cut):
        add_point(a, x[idx[j]], y[idx[j]], 1.0)
    for j in range(cut, n):
        add_point(b, x[idx[j]], y[idx[j]], 1.0)


@kernel
def split_steps(
    lines: LineArrays,
    x: np.ndarray,
    y: np.ndarray,
    r: np.ndarray,
    eps: float,
    eps_per_m: float,
    sigma: float,
    tol: np.ndarray,
    alpha: float,
    n_min: float,
    min_length: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, bool]:
    """Lines ``(m, first, last)`` of moments ``m`` ``(L, 6)`` with first / last inlier ``(L,)``
    (indices into the valid points ``x``, ``y``, ``r`` ``(A,)``), each split in two at a step
    (module docstring): a point belongs to a line when it lies within ``eps + eps_per_m * r`` m of
    it; ``sigma`` m is the scan's range noise (NaN: unknown, ``sigma_min`` is used); ``tol`` the
    consolidation's :class:`~segmenter.consolidate.Tolerances` array; ``alpha`` the test's level (0:
    no test); ``n_min`` points and ``min_length`` m: what an output line needs. Returns the lines in
    the same order, a split line's two pieces in its place, and whether any was split."""
    m, first, last = lines
    n_lines = m.shape[0]
    sigma_min = tol[T_SIGMA_MIN]
    rms_ratio = tol[T_RMS_RATIO]
    floor_alpha = tol[T_SIGMA_ALPHA] ** 2
    sig = sigma if sigma > 0.0 else 0.0  # NaN -> 0: the floor decides
    # pass 1: each cut line's two pieces (moments, first / last point) in slot cut_at[i] (-1:
    # not cut); the work arrays are made only for a line that may be a step, the output only
    # when one is
    cut_at = np.full(n_lines, -1, dtype=np.intp)
    piece_m = np.empty((0, 2, 6))
    piece_ends = np.empty((0, 4), dtype=np.intp)
    idx = np.empty(0, dtype=np.intp)
    pre = np.empty(0)
    acc = np.zeros(6)
    other = np.zeros(6)
    n_cut = 0
    for i in range(n_lines):
        # a line whose own inliers fit within rms_ratio of the noise floor is no step (the
        # test's second condition, on the inliers rather than the points within eps)
        if not (
            alpha > 0.0
            and m[i, 0] >= 2 * MIN_PIECE
            and rss_of(m[i]) > rms_ratio * rms_ratio * sigma_min * sigma_min * (m[i, 0] - 2.0)
        ):
            continue
        if idx.shape[0] == 0:
            idx = np.empty(x.shape[0], dtype=np.intp)
            pre = np.empty(x.shape[0] + 1)
            piece_m = np.empty((n_lines, 2, 6))
            piece_ends = np.empty((n_lines, 4), dtype=np.intp)
        n, var = _near(m[i], first[i], last[i], x, y, r, eps, eps_per_m, idx, acc)
        if n < 2 * MIN_PIECE:
            continue
        var = sig * sig * var / n
        if var < sigma_min * sigma_min:
            var = sigma_min * sigma_min
        rss1 = rss_of(acc)
        tries = n - 2 * MIN_PIECE + 1
        need = 2.0 * var * math.log(tries / alpha)  # the drop a step must make
        # the one line's rms over rms_ratio times the noise's: a line that fits as well as the
        # noise allows is no step (and the search below is spared)
        if not (rss1 > need and rss1 > rms_ratio * rms_ratio * var * (n - 2)):
            continue
        # rss of the first j points, then of the rest from the back
        acc[:] = 0.0
        pre[0] = 0.0
        for j in range(n):
            add_point(acc, x[idx[j]], y[idx[j]], 1.0)
            pre[j + 1] = rss_of(acc)
        acc[:] = 0.0
        best = math.inf
        cut = -1
        for j in range(n - 1, MIN_PIECE - 1, -1):
            add_point(acc, x[idx[j]], y[idx[j]], 1.0)
            if j <= n - MIN_PIECE:
                rss2 = pre[j] + rss_of(acc)
                if rss2 < best:
                    best = rss2
                    cut = j
        floor = sigma_min * sigma_min * n
        pooled = best if best > floor else floor
        if not (rss1 - best > need and rss1 > rms_ratio * rms_ratio * pooled):
            continue
        # a step: parallel pieces, one of them a line
        _pieces(idx, n, cut, x, y, acc, other)
        _, aa, _, _, va = fit5(acc, sigma_min)
        _, ab, _, _, vb = fit5(other, sigma_min)
        keep = 0  # pieces that can be output lines
        if _stands(acc, x, y, idx[0], idx[cut - 1], n_min, min_length):
            keep += 1
        if _stands(other, x, y, idx[cut], idx[n - 1], n_min, min_length):
            keep += 1
        # the pieces' alpha variances widened by the floor, as consolidation's are
        if keep > 0 and parallel(aa, va + floor_alpha, ab, vb + floor_alpha, tol[T_MAX_ANGLE]):
            cut_at[i] = n_cut
            piece_m[n_cut, 0] = acc
            piece_m[n_cut, 1] = other
            ends = piece_ends[n_cut]
            ends[0], ends[1], ends[2], ends[3] = idx[0], idx[cut - 1], idx[cut], idx[n - 1]
            n_cut += 1
    if n_cut == 0:
        return m, first, last, False
    # pass 2: the lines in order, a cut line's two pieces in its place
    out_m = np.empty((n_lines + n_cut, 6))
    out_f = np.empty(n_lines + n_cut, dtype=first.dtype)
    out_l = np.empty(n_lines + n_cut, dtype=last.dtype)
    k_out = 0
    for i in range(n_lines):
        c = cut_at[i]
        if c < 0:
            out_m[k_out] = m[i]
            out_f[k_out] = first[i]
            out_l[k_out] = last[i]
            k_out += 1
            continue
        for h in range(2):
            out_m[k_out + h] = piece_m[c, h]
            out_f[k_out + h] = piece_ends[c, 2 * h]
            out_l[k_out + h] = piece_ends[c, 2 * h + 1]
        k_out += 2
    return out_m, out_f, out_l, True
