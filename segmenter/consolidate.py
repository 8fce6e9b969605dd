"""One wall, one line: the final lines of a scan merged where they are one surface.

After the split, RANSAC and the neighbour merge, one wall can still come out as several lines:
pieces cut apart where a grazing wall's points thin out, or where spurious returns broke a run, and
overlapping duplicates. Two lines merge when

- their fitted lines agree: the Mahalanobis distance^2 of their ``(rho, alpha)`` is at most
  ``chi2``, with each line's covariance widened by a model-error floor (``sigma_rho`` m,
  ``sigma_alpha`` rad: walls are not perfectly straight, and a fit's covariance from hundreds of
  points is far smaller than that), and their directions differ by at most ``angle_deg``;
- their points fit one line: the rms of the merged total-least-squares fit is at most ``rms_ratio``
  times the pooled rms of the two fits (with ``sigma_min`` as the floor);
- they are near along the line: the gap between their extents, projected on the merged line, is
  at most ``max_gap`` m (negative gaps, overlaps, always pass);
- the scan shows the gap closed: no beam between them reaches farther than the line (an open
  doorway, an occlusion edge) and no two adjacent beams stop in front of it (an occluder: the
  wall's visible pieces stay apart). A beam without echo (a dark or glass patch) and a lone
  nearer beam (a spurious return) do not open a gap; a beam that does not cross the merged line
  does.

Distances are perpendicular to the merged line, in m; a beam's tolerance is ``eps + eps_per_m *
r`` or three times the pooled rms of the two lines, whichever is larger (the scan's own noise).
Plain loops over arrays, compiled with the rest of the kernel.
"""

from __future__ import annotations

import math

import numpy as np

from .fit import rms_of
from .jit import kernel
from .merge import chi2_fits, fit5, wrap


@kernel
def _widened(
    m: np.ndarray, sigma_min: float, floor_rho: float, floor_alpha: float, out: np.ndarray
) -> None:
    """``out`` ``(5,)``: :func:`~segmenter.merge.fit5` of moments ``m`` with the model-error
    floors added to the variances."""
    rho, alpha, v_rho, c_ra, v_alpha = fit5(m, sigma_min)
    out[0] = rho
    out[1] = alpha
    out[2] = v_rho + floor_rho
    out[3] = c_ra
    out[4] = v_alpha + floor_alpha


@kernel
def consolidate(
    m: np.ndarray,
    first: np.ndarray,
    last: np.ndarray,
    beam: np.ndarray,
    ax: np.ndarray,
    ay: np.ndarray,
    ranges: np.ndarray,
    angles: np.ndarray,
    eps: float,
    eps_per_m: float,
    range_min: float,
    lam: float,
    gap_sigma: float,
    sigma_min: float,
    chi2: float,
    sigma_rho: float,
    sigma_alpha: float,
    rms_ratio: float,
    angle_deg: float,
    max_gap: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, bool]:
    """Merge the lines that are one surface (module docstring); repeat until none merge.

    ``m`` ``(L, 6)`` line moments, ``first`` / ``last`` ``(L,)`` indices of each line's first /
    last inlier in the valid points ``beam``, ``ax``, ``ay`` ``(A,)``, lines sorted by
    ``first``; ``ranges`` / ``angles`` ``(N,)`` the scan (m, NaN = no echo; rad). Returns
    ``(m, first, last)`` in the same form and whether anything merged.
    """
    n_lines = m.shape[0]
    if n_lines < 2:
        return m, first, last, False
    cols = m.copy()
    fl = first.copy()
    ll = last.copy()
    max_da = math.radians(angle_deg)
    floor_rho, floor_alpha = sigma_rho * sigma_rho, sigma_alpha * sigma_alpha
    fits = np.empty((n_lines, 5))
    for i in range(n_lines):
        _widened(cols[i], sigma_min, floor_rho, floor_alpha, fits[i])
    changed = False
    n = n_lines
    while n > 1:
        best = -1.0
        bi = bj = -1
        for i in range(n):
            fi = (fits[i, 0], fits[i, 1], fits[i, 2], fits[i, 3], fits[i, 4])
            for j in range(i + 1, n):
                da = abs(wrap(fi[1] - fits[j, 1]))
                if math.pi - da < da:
                    da = math.pi - da  # normals of one line near the origin may flip
                fj = (fits[j, 0], fits[j, 1], fits[j, 2], fits[j, 3], fits[j, 4])
                if da > max_da or chi2_fits(fi, fj) > chi2:
                    continue
                score = _pair_score(
                    cols[i], cols[j], fl[i], ll[i], fl[j], ll[j], beam, ax, ay, ranges, angles,
                    eps, eps_per_m, range_min, lam, gap_sigma, sigma_min, rms_ratio, max_gap,
                )  # fmt: skip
                if score >= 0.0 and (bi < 0 or score < best):
                    best, bi, bj = score, i, j
        if bi < 0:
            break
        cols[bi] += cols[bj]
        _widened(cols[bi], sigma_min, floor_rho, floor_alpha, fits[bi])
        fl[bi] = min(fl[bi], fl[bj])
        ll[bi] = max(ll[bi], ll[bj])
        for k in range(bj, n - 1):  # line bj deleted
            cols[k] = cols[k + 1]
            fits[k] = fits[k + 1]
            fl[k] = fl[k + 1]
            ll[k] = ll[k + 1]
        n -= 1
        order = np.argsort(fl[:n], kind="mergesort")
        cols[:n] = cols[order]
        fits[:n] = fits[order]
        fl[:n] = fl[order]
        ll[:n] = ll[order]
        changed = True
    if not changed:
        return m, first, last, False
    return cols[:n].copy(), fl[:n].copy(), ll[:n].copy(), True


@kernel
def _pair_score(
    ca: np.ndarray,
    cb: np.ndarray,
    fa: int,
    la: int,
    fb: int,
    lb: int,
    beam: np.ndarray,
    ax: np.ndarray,
    ay: np.ndarray,
    ranges: np.ndarray,
    angles: np.ndarray,
    eps: float,
    eps_per_m: float,
    range_min: float,
    lam: float,
    gap_sigma: float,
    sigma_min: float,
    rms_ratio: float,
    max_gap: float,
) -> float:
    """The merged rms over the allowed rms (< 1: merge; lower is better), or -1 when the two
    lines (moments ``ca`` / ``cb`` ``(6,)``, first / last valid-point indices) must not
    merge."""
    merged = ca + cb
    n = merged[0]
    ra = rms_of(ca)
    rb = rms_of(cb)
    pooled = math.sqrt((ca[0] * (ra * ra) + cb[0] * (rb * rb)) / n)
    allowed = rms_ratio * (sigma_min if sigma_min > pooled else pooled)
    ratio = rms_of(merged) / allowed
    if not ratio <= 1.0:
        return -1.0
    rho, alpha, _, _, _ = fit5(merged, sigma_min)
    c, s = math.cos(alpha), math.sin(alpha)
    tx, ty = -s, c  # direction along the line
    ta0, ta1 = ax[fa] * tx + ay[fa] * ty, ax[la] * tx + ay[la] * ty
    if ta1 < ta0:
        ta0, ta1 = ta1, ta0
    tb0, tb1 = ax[fb] * tx + ay[fb] * ty, ax[lb] * tx + ay[lb] * ty
    if tb1 < tb0:
        tb0, tb1 = tb1, tb0
    gap = tb0 - ta1
    if ta0 - tb1 > gap:
        gap = ta0 - tb1
    if gap > max_gap:
        return -1.0
    if gap > 0.0:
        lo, hi = (la, fb) if la < fb else (lb, fa)
        # the tolerance follows the noise the two lines show (3 sigma), never under eps
        closed = _gap_closed(
            beam[lo] + 1, beam[hi], ranges, angles, rho, c, s, eps, eps_per_m, 3.0 * pooled,
            range_min, lam, gap_sigma,
        )  # fmt: skip
        if not closed:
            return -1.0
    return ratio


@kernel
def _gap_closed(
    k0: int,
    k1: int,
    ranges: np.ndarray,
    angles: np.ndarray,
    rho: float,
    c: float,
    s: float,
    eps: float,
    eps_per_m: float,
    noise_tol: float,
    range_min: float,
    lam: float,
    gap_sigma: float,
) -> bool:
    """Whether beams ``k0 .. k1 - 1`` show the line ``x c + y s = rho`` continuing: none reaches
    beyond it or misses it, and no two adjacent ones stop in front of it on one surface (``lam``
    rad and ``gap_sigma`` m: the breakpoint rule of the runs)."""
    inv_sin_lam = 1.0 / math.sin(lam)
    if k1 <= k0:
        return True  # no beam between them
    dth = angles[k0] - angles[k0 - 1]  # k0 >= 1: a line's last beam comes before it
    before = math.nan  # range of the previous beam when it stopped in front of the line
    for k in range(k0, k1):
        along = math.cos(angles[k]) * c + math.sin(angles[k]) * s
        if along <= 0.02:
            return False  # the beam runs (almost) parallel to the line or away from it
        r = ranges[k]
        if not r >= range_min:  # no echo (NaN) or too near to mean anything
            before = math.nan
            continue
        offset = r * along - rho  # > 0: beyond the line
        tol = eps + eps_per_m * rho / along
        if noise_tol > tol:
            tol = noise_tol
        if offset > tol:
            return False
        if offset < -tol:
            # two adjacent beams in front on one surface (the run rule's breakpoint distance):
            # an occluder; spurious returns scatter in range
            near = before if before < r else r
            if abs(r - before) <= near * abs(dth) * inv_sin_lam + gap_sigma:
                return False
            before = r
        else:
            before = math.nan
    return True
