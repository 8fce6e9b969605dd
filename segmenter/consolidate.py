"""One wall, one line: the final lines of a scan merged where they are one surface.

After the split, RANSAC and the neighbour merge, one wall can still come out as several lines:
pieces cut apart where a grazing wall's points thin out, or where spurious returns broke a run, and
overlapping duplicates. Two lines merge when

- their fitted lines agree: the Mahalanobis distance^2 of their ``(rho, alpha)`` is at most
  ``chi2``, with each line's covariance widened by a model-error floor (``sigma_rho`` m,
  ``sigma_alpha`` rad: walls are not perfectly straight, and a fit's covariance from hundreds of
  points is far smaller than that), and their directions differ by at most ``max_angle`` or,
  when larger, three sigma of the difference (the widened variances: short noisy pieces);
- their points fit one line: the rms of the merged total-least-squares fit is at most ``rms_ratio``
  times the pooled rms of the two fits (with ``sigma_min`` as the floor);
- they are near along the line: the gap between their extents, projected on the merged line, is
  at most ``max_gap`` m (negative gaps, overlaps, always pass);
- the scan shows the gap closed: no beam between them reaches far past the line and no two
  adjacent beams past it at all (an open doorway, an occlusion edge), and no adjacent beams stop
  in front of it on one surface at least 1 cm wide (an occluder: the wall's visible pieces stay
  apart). A beam without echo (a dark or glass patch), a lone nearer beam (a spurious return)
  and a lone beam just past the tolerance (the noise's tail) do not open a gap; a beam that does
  not cross the merged line does.

Distances are perpendicular to the merged line, in m; a beam's tolerance is ``eps + eps_per_m *
r`` or three times the pooled rms of the two lines, whichever is larger (the scan's own noise).
Plain loops over arrays, compiled with the rest of the kernel.
"""

from __future__ import annotations

import math
from dataclasses import astuple, dataclass

import numpy as np

from scanseg.jit import kernel

from .fit import BeamArrays, LineArrays, PointArrays, rms_of
from .merge import chi2_fits, fit5, wrap
from .params import Params

#: m, the narrowest occluder: two adjacent beams 0.5 deg apart span 1 cm at 0.57 m; a nearer pair
#: in front of a wall is a wire at most, and far likelier two spurious returns
MIN_OCCLUDER_WIDTH = 0.01


@dataclass(frozen=True, slots=True)
class Tolerances:
    """The numbers of the merge test (module docstring); metres and radians. The kernel takes
    them as :meth:`array` (indices ``T_*``)."""

    eps: float  # m, a beam's tolerance at range 0 ...
    eps_per_m: float  # ... growing by this much per metre
    range_min: float  # m, nearer readings say nothing
    lam: float  # rad, the runs' breakpoint angle (adjacent in-front beams on one surface)
    gap_sigma: float  # m, added to that breakpoint distance
    sigma_min: float  # m, floor of the point noise
    chi2: float  # bound on the Mahalanobis distance^2 of (rho, alpha)
    sigma_rho: float  # m, model-error floor of rho ...
    sigma_alpha: float  # rad, ... and of alpha
    rms_ratio: float  # merged rms at most this times the pooled rms
    max_angle: float  # rad, directions at most this far apart
    max_gap: float  # m, gap along the line at most this

    @classmethod
    def of(cls, p: Params, eps: float | None = None) -> Tolerances:
        """The tolerances of parameters ``p`` (``eps`` m: the scan's own, default ``p.eps``)."""
        return cls(
            eps=p.eps if eps is None else eps,
            eps_per_m=p.eps_per_m,
            range_min=p.range_min,
            lam=math.radians(p.gap_lambda_deg),
            gap_sigma=p.gap_sigma,
            sigma_min=p.sigma_min,
            chi2=p.merge_chi2,
            sigma_rho=p.consolidate_sigma_rho,
            sigma_alpha=math.radians(p.consolidate_sigma_alpha_deg),
            rms_ratio=p.consolidate_rms_ratio,
            max_angle=math.radians(p.consolidate_angle_deg),
            max_gap=p.consolidate_gap,
        )

    def array(self) -> np.ndarray:
        """The fields in order as a float64 ``(12,)`` array."""
        return np.array(astuple(self), dtype=np.float64)


# indices of the fields in Tolerances.array()
T_EPS, T_EPS_PER_M, T_RANGE_MIN, T_LAM, T_GAP_SIGMA, T_SIGMA_MIN = 0, 1, 2, 3, 4, 5
T_CHI2, T_SIGMA_RHO, T_SIGMA_ALPHA, T_RMS_RATIO, T_MAX_ANGLE, T_MAX_GAP = 6, 7, 8, 9, 10, 11
N_TOLERANCES = 12


@kernel
def parallel(a: float, va: float, b: float, vb: float, max_angle: float) -> bool:
    """Whether directions ``a``, ``b`` (rad, widened variances ``va``, ``vb`` rad^2) are one
    line's: at most ``max_angle`` apart or, when wider, three sigma of the difference (short
    noisy pieces: a fixed cap cuts them apart in one scan and not the next)."""
    da = abs(wrap(a - b))
    if math.pi - da < da:
        da = math.pi - da  # normals of one line near the origin may flip
    cap = 3.0 * math.sqrt(va + vb)
    return da <= (cap if cap > max_angle else max_angle)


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
def consolidate_lines(
    lines: LineArrays, pts: PointArrays, beams: BeamArrays, tol: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, bool]:
    """Merge the lines that are one surface (module docstring); repeat until none merge.

    ``lines`` ``(m, first, last)``: ``m`` ``(L, 6)`` line moments, ``first`` / ``last`` ``(L,)``
    indices of each line's first / last inlier in the valid points ``pts`` (``(A,)`` each),
    lines sorted by ``first``; ``beams`` the scan's beams; ``tol`` the :class:`Tolerances` as
    an array. Returns ``(m, first, last)`` in the same form and whether anything merged.
    """
    m, first, last = lines
    n_lines = m.shape[0]
    if n_lines < 2:
        return m, first, last, False
    cols = m.copy()
    fl = first.copy()
    ll = last.copy()
    sigma_min = tol[T_SIGMA_MIN]
    floor_rho, floor_alpha = tol[T_SIGMA_RHO] ** 2, tol[T_SIGMA_ALPHA] ** 2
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
                fj = (fits[j, 0], fits[j, 1], fits[j, 2], fits[j, 3], fits[j, 4])
                if not parallel(fi[1], fi[4], fj[1], fj[4], tol[T_MAX_ANGLE]):
                    continue
                if chi2_fits(fi, fj) > tol[T_CHI2]:
                    continue
                ends = (fl[i], ll[i], fl[j], ll[j])
                score = _pair_score(cols[i], cols[j], ends, pts, beams, tol)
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
    ends: tuple[int, int, int, int],
    pts: PointArrays,
    beams: BeamArrays,
    tol: np.ndarray,
) -> float:
    """The merged rms over the allowed rms (< 1: merge; lower is better), or -1 when the two
    lines (moments ``ca`` / ``cb`` ``(6,)``; ``ends`` their first / last valid-point indices,
    ``(first a, last a, first b, last b)``) must not merge."""
    fa, la, fb, lb = ends
    ax, ay, _, _, beam = pts
    sigma_min = tol[T_SIGMA_MIN]
    merged = ca + cb
    n = merged[0]
    ra = rms_of(ca)
    rb = rms_of(cb)
    pooled = math.sqrt((ca[0] * (ra * ra) + cb[0] * (rb * rb)) / n)
    allowed = tol[T_RMS_RATIO] * (sigma_min if sigma_min > pooled else pooled)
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
    if gap > tol[T_MAX_GAP]:
        return -1.0
    if gap > 0.0:
        lo, hi = (la, fb) if la < fb else (lb, fa)
        # the tolerance follows the noise the two lines show (3 sigma), never under eps
        k0, k1 = beam[lo] + 1, beam[hi]
        closed = _gap_closed(k0, k1, beams, rho, c, s, 3.0 * pooled, tol)
        if not closed:
            return -1.0
    return ratio


@kernel
def _gap_closed(
    k0: int,
    k1: int,
    beams: BeamArrays,
    rho: float,
    c: float,
    s: float,
    noise_tol: float,
    tol: np.ndarray,
) -> bool:
    """Whether beams ``k0 .. k1 - 1`` show the line ``x c + y s = rho`` continuing: none reaches
    beyond it or misses it, and no two adjacent ones stop in front of it on one surface (the
    breakpoint rule of the runs). A beam's tolerance is the larger of ``noise_tol`` m and
    ``eps + eps_per_m * range``."""
    ranges, angles, cos, sin = beams
    inv_sin_lam = 1.0 / math.sin(tol[T_LAM])
    eps, eps_per_m = tol[T_EPS], tol[T_EPS_PER_M]
    range_min, gap_sigma = tol[T_RANGE_MIN], tol[T_GAP_SIGMA]
    if k1 <= k0:
        return True  # no beam between them
    dth = abs(angles[k0] - angles[k0 - 1])  # k0 >= 1: a line's last beam comes before it
    before = math.nan  # range of the previous beam when it stopped in front of the line
    width = 0.0  # m, how wide the surface in front seen by the beams so far is
    beyond = False  # the previous beam saw past the line
    for k in range(k0, k1):
        along = cos[k] * c + sin[k] * s
        if along <= 0.02:
            return False  # the beam runs (almost) parallel to the line or away from it
        r = ranges[k]
        if not r >= range_min:  # no echo (NaN) or too near to mean anything
            before = math.nan
            beyond = False
            continue
        offset = r * along - rho  # > 0: beyond the line
        tol_k = eps + eps_per_m * rho / along
        if noise_tol > tol_k:
            tol_k = noise_tol
        if offset > tol_k:
            # the scan sees past the line: two adjacent beams, or one far past it (a lone beam
            # just past the tolerance is the noise's tail)
            if beyond or offset > 3.0 * tol_k:
                return False
            beyond = True
            before = math.nan
            continue
        beyond = False
        if offset < -tol_k:
            # adjacent beams in front on one surface (the run rule's breakpoint distance) and
            # together as wide as a real object: an occluder; spurious returns scatter in range
            near = before if before < r else r
            if abs(r - before) <= near * dth * inv_sin_lam + gap_sigma:
                width += r * dth
                if width >= MIN_OCCLUDER_WIDTH:
                    return False
            else:
                width = r * dth
            before = r
        else:
            before = math.nan
    return True
