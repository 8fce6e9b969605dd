"""Merge of neighbouring collinear lines: a chi-square test on (rho, alpha) across small gaps."""

from __future__ import annotations

import math

import numpy as np

from .fit import Fit, wrap
from .points import Points


def _chi2(fit: Fit, cov: np.ndarray, j: np.ndarray, k: np.ndarray) -> np.ndarray:
    """Mahalanobis distance^2 of ``(rho, alpha)`` of lines j and k, covariances summed."""
    s = cov[j] + cov[k]
    det = s[:, 0, 0] * s[:, 1, 1] - s[:, 0, 1] * s[:, 1, 0]
    det = np.maximum(det, 1e-300)
    best = np.full(j.shape[0], np.inf)
    for flip in (False, True):  # near the origin (rho ~ 0) the same line may flip by pi
        if flip:
            dr = fit.rho[j] + fit.rho[k]
            da = wrap(fit.alpha[j] - fit.alpha[k] - math.pi)
        else:
            dr = fit.rho[j] - fit.rho[k]
            da = wrap(fit.alpha[j] - fit.alpha[k])
        q = (s[:, 1, 1] * dr * dr - 2.0 * s[:, 0, 1] * dr * da + s[:, 0, 0] * da * da) / det
        np.minimum(best, q, out=best)
    return best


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
    passes: int = 4,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Merge chains of beam-order neighbours that pass the test; refit from summed moments.

    ``m`` ``(6, L)`` line moments, ``first`` / ``last`` ``(L,)`` point index of each line's first
    and last inlier, lines sorted by ``first``. Neighbours merge when at most ``gap_beams`` beams
    lie between them, their facing endpoints are within ``gap`` m plus the adaptive beam spacing,
    and no other run (an occluder) lies between their runs; and either ``chi2`` bounds the
    Mahalanobis distance of their ``(rho, alpha)`` or the fit of their points together has an rms
    of at most ``rms`` m (``rms`` 0: chi-square only).
    """
    run_of = np.zeros(pts.x.shape[0], dtype=np.intp)
    run_of[pts.run_start[1:]] = 1
    run_of = np.cumsum(run_of)
    for _ in range(passes):
        n_lines = m.shape[1]
        if n_lines < 2:
            break
        j = np.arange(n_lines - 1)
        k = j + 1
        lj = last[j]
        fk = first[k]
        db = pts.beam[fk] - pts.beam[lj] - 1
        dx = pts.x[fk] - pts.x[lj]
        dy = pts.y[fk] - pts.y[lj]
        dth = np.minimum(np.abs(pts.theta[fk] - pts.theta[lj]), lam - 1e-3)
        rmin = np.minimum(pts.r[fk], pts.r[lj])
        thr = gap + rmin * np.sin(dth) / np.sin(lam - dth)
        near = (db <= gap_beams) & (dx * dx + dy * dy <= thr * thr)
        # across runs only from one run to the next: no other run (an occluder) in between
        near &= run_of[fk] - run_of[lj] <= 1
        if not near.any():
            break
        fit = Fit(m)
        cov = fit.covariance(sigma_min)
        ok = near.copy()
        jn, kn = j[near], k[near]
        ok[near] = _chi2(fit, cov, jn, kn) <= chi2
        if rms > 0.0:
            ok[near] |= Fit(m[:, jn] + m[:, kn]).rms <= rms
        if not ok.any():
            break
        starts = np.flatnonzero(np.concatenate(([True], ~ok)))
        m = np.add.reduceat(m, starts, axis=1)
        first = np.minimum.reduceat(first, starts)
        last = np.maximum.reduceat(last, starts)
    return m, first, last
