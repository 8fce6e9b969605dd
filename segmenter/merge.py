"""Merge of neighbouring collinear lines: a chi-square test on (rho, alpha) across small gaps
(compiled kernel piece)."""

from __future__ import annotations

import math

import numpy as np

from scanseg.jit import kernel

from .fit import LineArrays, PointArrays, add_point, fit_cov, rms_of


@kernel
def wrap(a: float) -> float:
    """``a`` (rad) wrapped to ``[-pi, pi)``."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


@kernel
def fit5(m: np.ndarray, sigma_min: float) -> tuple[float, float, float, float, float]:
    """``(rho, alpha, var rho, cov rho alpha, var alpha)`` of the fit of moments ``m`` ``(6,)``
    (:func:`~segmenter.fit.fit_cov`)."""
    c, s, rho, _, c00, c01, c11 = fit_cov(m, sigma_min)
    return rho, math.atan2(s, c), c00, c01, c11


@kernel
def chi2_fits(
    fj: tuple[float, float, float, float, float], fk: tuple[float, float, float, float, float]
) -> float:
    """Mahalanobis distance^2 of the ``(rho, alpha)`` of two :func:`fit5` results, covariances
    summed. Normals more than 90 deg apart are compared as ``(-rho, alpha + pi)``: near the
    origin the same line may have either."""
    rj, aj, c00j, c01j, c11j = fj
    rk, ak, c00k, c01k, c11k = fk
    s00 = c00j + c00k
    s01 = c01j + c01k
    s11 = c11j + c11k
    da = wrap(aj - ak)
    if abs(da) > 0.5 * math.pi:
        dr = rj + rk
        da = wrap(da - math.pi)
    else:
        dr = rj - rk
    det = max(s00 * s11 - s01 * s01, 1e-300)
    return (s11 * dr * dr - 2.0 * s01 * dr * da + s00 * da * da) / det


@kernel
def merge_adjacent(
    lines: LineArrays,
    pts: PointArrays,
    run_start: np.ndarray,
    chi2: float,
    gap_beams: int,
    gap: float,
    lam: float,
    sigma_min: float,
    rms: float,
    passes: int = 2,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Merge chains of beam-order neighbours that pass the test; refit from summed moments.

    ``lines`` ``(m, first, last)``: ``m`` ``(L, 6)`` line moments, ``first`` / ``last`` ``(L,)``
    point index of each line's first and last inlier, lines sorted by ``first``; ``pts`` the points
    ``(x, y, r, theta, beam)``, each ``(P,)``, and their runs' starts ``run_start``. Neighbours
    merge when at most ``gap_beams`` beams lie between them, their facing endpoints are within
    ``gap`` m plus the adaptive beam spacing, and no other run (an occluder) lies between their
    runs; and either ``chi2`` bounds the Mahalanobis distance of their ``(rho, alpha)`` or the fit
    of their points together has an rms of at most ``rms`` m (``rms`` 0: chi-square only). Returns
    the merged ``(m, first, last)``."""
    m, first, last = lines
    x, y, r, theta, beam = pts
    if m.shape[0] < 2:
        return m, first, last
    inv_sin = 1.0 / math.sin(lam)
    max_beams = gap_beams + 1
    both = np.empty(6)
    for _ in range(passes):
        n = m.shape[0]
        if n < 2:
            break
        ok = np.zeros(n - 1, dtype=np.bool_)
        seen = False
        n_ok = 0
        for j in range(n - 1):
            pl = last[j]
            pf = first[j + 1]
            if beam[pf] - beam[pl] > max_beams:
                continue
            # a point's run: the number of run starts at or before it
            run_f = np.searchsorted(run_start, pf, side="right")
            if run_f - np.searchsorted(run_start, pl, side="right") > 1:
                continue
            # the adaptive beam spacing across the gap, as in the run breaks (small angles)
            thr = gap + min(r[pf], r[pl]) * (theta[pf] - theta[pl]) * inv_sin
            dx = x[pf] - x[pl]
            dy = y[pf] - y[pl]
            if dx * dx + dy * dy > thr * thr:
                continue
            seen = True
            good = chi2_fits(fit5(m[j], sigma_min), fit5(m[j + 1], sigma_min)) <= chi2
            if not good and rms > 0.0:
                both[:] = m[j] + m[j + 1]
                good = rms_of(both) <= rms
            ok[j] = good
            n_ok += good
        if not seen or n_ok == 0:
            break
        # chains of lines joined by ok, summed head + (rest in order); a point in two
        # neighbours (a shared split vertex) counts once
        n_new = n - n_ok
        nm = np.empty((n_new, 6))
        nf = np.empty(n_new, dtype=first.dtype)
        nl = np.empty(n_new, dtype=last.dtype)
        rest = np.empty(6)
        c = np.empty(6)
        h = 0
        i = 0
        while h < n:
            t = h
            while t < n - 1 and ok[t]:
                t += 1
            lo = first[h]
            hi = last[h]
            for k in range(h + 1, t + 1):
                c[:] = m[k]
                if last[k - 1] == first[k]:
                    add_point(c, x[first[k]], y[first[k]], -1.0)
                if k == h + 1:
                    rest[:] = c
                else:
                    rest += c
                lo = min(lo, first[k])
                hi = max(hi, last[k])
            if t > h:
                nm[i] = m[h] + rest
            else:
                nm[i] = m[h]
            nf[i] = lo
            nl[i] = hi
            i += 1
            h = t + 1
        m, first, last = nm, nf, nl
    return m, first, last
