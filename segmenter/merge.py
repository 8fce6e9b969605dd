"""Merge of neighbouring collinear lines: a chi-square test on (rho, alpha) across small gaps."""

from __future__ import annotations

import math
from bisect import bisect_right as bisect

import numpy as np

from .points import Points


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
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Merge chains of beam-order neighbours that pass the test; refit from summed moments.

    ``m`` ``(6, L)`` line moments, ``first`` / ``last`` ``(L,)`` point index of each line's first
    and last inlier, lines sorted by ``first``. Neighbours merge when at most ``gap_beams`` beams
    lie between them, their facing endpoints are within ``gap`` m plus the adaptive beam spacing,
    and no other run (an occluder) lies between their runs; and either ``chi2`` bounds the
    Mahalanobis distance of their ``(rho, alpha)`` or the fit of their points together has an rms
    of at most ``rms`` m (``rms`` 0: chi-square only). Returns the merged ``(m, first, last)``.
    """
    n_lines = m.shape[1]
    if n_lines < 2:
        return m, first, last
    # the few lines are handled as Python floats (numpy calls cost more than the arithmetic);
    # the facing end points' data is read point by point, only for the pairs that need it
    px, py, pr, pt, pb = pts.x.item, pts.y.item, pts.r.item, pts.theta.item, pts.beam.item
    run_start = pts.run_start.tolist()  # a point's run: bisect_right(run_start, point)
    cols = m.T.tolist()
    fl = first.tolist()
    ll = last.tolist()
    inv_sin = 1.0 / math.sin(lam)
    max_beams = gap_beams + 1
    merged = False
    fits: dict[int, tuple[float, float, float, float, float]] = {}
    for _ in range(passes):
        n = len(cols)
        if n < 2:
            break
        ok = [False] * (n - 1)
        fits.clear()
        seen = False
        for j in range(n - 1):
            pl = ll[j]
            pf = fl[j + 1]
            if pb(pf) - pb(pl) > max_beams or bisect(run_start, pf) - bisect(run_start, pl) > 1:
                continue
            # the adaptive beam spacing across the gap, as in the run breaks (small angles)
            thr = gap + min(pr(pf), pr(pl)) * (pt(pf) - pt(pl)) * inv_sin
            dx = px(pf) - px(pl)
            dy = py(pf) - py(pl)
            if dx * dx + dy * dy > thr * thr:
                continue
            seen = True
            fj = fits.get(j) or fits.setdefault(j, _fit(cols[j], sigma_min))
            fk = fits.get(j + 1) or fits.setdefault(j + 1, _fit(cols[j + 1], sigma_min))
            good = _chi2_one(fj, fk) <= chi2
            if not good and rms > 0.0:
                good = _rms([u + v for u, v in zip(cols[j], cols[j + 1], strict=True)]) <= rms
            ok[j] = good
        if not seen or not any(ok):
            break
        merged = True
        # chains of lines joined by ok; summed as np.add.reduceat does (head + (rest in order))
        chains: list[list[int]] = [[0]]
        for j in range(n - 1):
            if ok[j]:
                chains[-1].append(j + 1)
            else:
                chains.append([j + 1])
        new_cols = []
        new_f = []
        new_l = []
        for ch in chains:
            h = ch[0]
            if len(ch) == 1:
                new_cols.append(cols[h])
                new_f.append(fl[h])
                new_l.append(ll[h])
                continue
            rest: list[float] | None = None
            for k in ch[1:]:
                c = cols[k]
                if ll[k - 1] == fl[k]:
                    # a point in both (a shared split vertex) counts once in the merged line
                    x = px(fl[k])
                    y = py(fl[k])
                    c = [c[0] - 1.0, c[1] - x, c[2] - y, c[3] - x * x, c[4] - x * y, c[5] - y * y]
                rest = c if rest is None else [u + v for u, v in zip(rest, c, strict=True)]
            assert rest is not None
            new_cols.append([u + v for u, v in zip(cols[h], rest, strict=True)])
            new_f.append(min(fl[k] for k in ch))
            new_l.append(max(ll[k] for k in ch))
        cols, fl, ll = new_cols, new_f, new_l
    if not merged:
        return m, first, last
    m = np.array(cols, dtype=np.float64).T.copy()
    return m, np.array(fl, dtype=np.intp), np.array(ll, dtype=np.intp)


def _centred(mc: list[float]) -> tuple[float, float, float, float, float, float]:
    """``(n, mean x, mean y, cxx, cxy, cyy)`` of one line's moments ``mc`` (m, m^2), as
    :class:`~segmenter.fit.Fit` computes them."""
    n, sx, sy, sxx, sxy, syy = mc
    inv = 1.0 / max(n, 1.0)
    mx = sx * inv
    my = sy * inv
    return n, mx, my, sxx * inv - mx * mx, sxy * inv - mx * my, syy * inv - my * my


def _fit(mc: list[float], sigma_min: float) -> tuple[float, float, float, float, float]:
    """``(rho, alpha, var rho, cov rho alpha, var alpha)`` of one line's moments, as
    :class:`~segmenter.fit.Fit` computes them."""
    n, mx, my, cxx, cxy, cyy = _centred(mc)
    a = 0.5 * math.atan2(-2.0 * cxy, cyy - cxx)
    c = math.cos(a)
    s = math.sin(a)
    rho = mx * c + my * s
    if rho < 0:
        c, s, rho = -c, -s, -rho
    half = 0.5 * (cxx + cyy)
    rad = math.hypot(0.5 * (cxx - cyy), cxy)
    dof = max(n - 2.0, 1.0)
    var = max(max(half - rad, 0.0) * n / dof, sigma_min * sigma_min)
    va = var / max(n * (half + rad), 1e-12)
    u_c = my * c - mx * s
    return rho, math.atan2(s, c), var / n + u_c * u_c * va, u_c * va, va


def _rms(mc: list[float]) -> float:
    """rms orthogonal residual (m) of the TLS fit of moments ``mc``."""
    _, _, _, cxx, cxy, cyy = _centred(mc)
    return math.sqrt(max(0.5 * (cxx + cyy) - math.hypot(0.5 * (cxx - cyy), cxy), 0.0))


def _wrap1(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def _chi2_one(fj: tuple[float, ...], fk: tuple[float, ...]) -> float:
    """Mahalanobis distance^2 of ``(rho, alpha)`` of two :func:`_fit` results, covariances
    summed. Normals more than 90 deg apart are compared as ``(-rho, alpha + pi)``: near the
    origin the same line may have either."""
    rj, aj, c00j, c01j, c11j = fj
    rk, ak, c00k, c01k, c11k = fk
    s00 = c00j + c00k
    s01 = c01j + c01k
    s11 = c11j + c11k
    da = _wrap1(aj - ak)
    if abs(da) > 0.5 * math.pi:
        dr = rj + rk
        da = _wrap1(da - math.pi)
    else:
        dr = rj - rk
    det = max(s00 * s11 - s01 * s01, 1e-300)
    return (s11 * dr * dr - 2.0 * s01 * dr * da + s00 * da * da) / det
