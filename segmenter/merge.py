"""Merge of neighbouring collinear lines: a chi-square test on (rho, alpha) across small gaps."""

from __future__ import annotations

import math

import numpy as np

from .fit import Fit, wrap
from .points import Points


def _chi2(fit: Fit, sigma_min: float, j: np.ndarray, k: np.ndarray) -> np.ndarray:
    """Mahalanobis distance^2 of ``(rho, alpha)`` of lines j and k, covariances summed.

    Normals more than 90 deg apart are compared as ``(-rho, alpha + pi)``: near the origin the
    same line may have either.
    """
    c00, c01, c11 = fit.cov_terms(sigma_min)
    s00 = c00[j] + c00[k]
    s01 = c01[j] + c01[k]
    s11 = c11[j] + c11[k]
    rho, alpha = fit.rho, fit.alpha
    da = wrap(alpha[j] - alpha[k])
    flip = np.abs(da) > 0.5 * math.pi
    if np.count_nonzero(flip):
        dr = np.where(flip, rho[j] + rho[k], rho[j] - rho[k])
        da = np.where(flip, wrap(da - math.pi), da)
    else:
        dr = rho[j] - rho[k]
    det = np.maximum(s00 * s11 - s01 * s01, 1e-300)
    return (s11 * dr * dr - 2.0 * s01 * dr * da + s00 * da * da) / det


def merge_adjacent(
    m: np.ndarray,
    first: np.ndarray,
    last: np.ndarray,
    pts: Points,
    *,
    chi2: float,
    gap_beams: int,
    gap: float,
    lam: float,
    sigma_min: float,
    rms: float = 0.0,
    passes: int = 2,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, Fit | None]:
    """Merge chains of beam-order neighbours that pass the test; refit from summed moments.

    ``m`` ``(6, L)`` line moments, ``first`` / ``last`` ``(L,)`` point index of each line's first
    and last inlier, lines sorted by ``first``. Neighbours merge when at most ``gap_beams`` beams
    lie between them, their facing endpoints are within ``gap`` m plus the adaptive beam spacing,
    and no other run (an occluder) lies between their runs; and either ``chi2`` bounds the
    Mahalanobis distance of their ``(rho, alpha)`` or the fit of their points together has an rms
    of at most ``rms`` m (``rms`` 0: chi-square only). Returns the merged ``(m, first, last)``
    and their :class:`Fit` when one was computed for exactly these lines (else None).
    """
    run_of = np.zeros(pts.x.shape[0], dtype=np.intp)
    run_of[pts.run_start[1:]] = 1
    run_of = run_of.cumsum()
    fit: Fit | None = None
    inv_sin = 1.0 / math.sin(lam)
    for _ in range(passes):
        n_lines = m.shape[1]
        if n_lines < 2:
            break
        lj = last[:-1]
        fk = first[1:]
        dx = pts.x[fk] - pts.x[lj]
        dy = pts.y[fk] - pts.y[lj]
        # the adaptive beam spacing across the gap, as in the run breaks (small angles)
        thr = gap + np.minimum(pts.r[fk], pts.r[lj]) * (pts.theta[fk] - pts.theta[lj]) * inv_sin
        near = (pts.beam[fk] - pts.beam[lj] <= gap_beams + 1) & (dx * dx + dy * dy <= thr * thr)
        # across runs only from one run to the next: no other run (an occluder) in between
        near &= run_of[fk] - run_of[lj] <= 1
        jn = near.nonzero()[0]
        if jn.shape[0] == 0:
            break
        fit = Fit(m)
        kn = jn + 1
        good = _chi2(fit, sigma_min, jn, kn) <= chi2
        if rms > 0.0:
            good |= Fit(m[:, jn] + m[:, kn]).rms <= rms
        if not np.count_nonzero(good):
            break
        fit = None
        ok = np.zeros(n_lines - 1, dtype=bool)
        ok[jn[good]] = True
        # a point in both (a shared split vertex) counts once in the merged line
        shared = (ok & (last[:-1] == first[1:])).nonzero()[0] + 1
        if shared.shape[0]:
            m = m.copy()
            px, py = pts.x[first[shared]], pts.y[first[shared]]
            m[:, shared] -= np.stack((np.ones_like(px), px, py, px * px, px * py, py * py))
        starts = np.concatenate(([True], ~ok)).nonzero()[0]
        m = np.add.reduceat(m, starts, axis=1)
        first = np.minimum.reduceat(first, starts)
        last = np.maximum.reduceat(last, starts)
    return m, first, last, fit
