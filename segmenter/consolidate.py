"""One wall, one line: the final lines of a scan merged where they are one surface.

After the split, RANSAC and the neighbour merge, one wall can still come out as several lines:
pieces cut apart where a grazing wall's points thin out, or where spurious returns broke a run, and
overlapping duplicates. Two lines merge when

- their fitted lines agree: the Mahalanobis distance^2 of their ``(rho, alpha)`` is at most
  ``chi2``, with each line's covariance widened by a model-error floor (``sigma_rho`` m,
  ``sigma_alpha`` rad: walls are not perfectly straight, and a fit's covariance from hundreds of
  points is far smaller than that), and their directions differ by at most ``max_angle``;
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
Written as plain loops over arrays: the few lines of a scan cost less so than as array ops.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .merge import _chi2_one, _fit, _rms
from .params import Params
from .points import Points

#: m, the narrowest occluder: two adjacent beams 0.5 deg apart span 1 cm at 0.57 m; a nearer pair
#: in front of a wall is a wire at most, and far likelier two spurious returns
MIN_OCCLUDER_WIDTH = 0.01


@dataclass(frozen=True, slots=True)
class Tolerances:
    """The numbers of the merge test (module docstring); metres and radians."""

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


def consolidate(
    m: np.ndarray,
    first: np.ndarray,
    last: np.ndarray,
    pts: Points,
    ranges: np.ndarray,
    angles: np.ndarray,
    tol: Tolerances,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, bool]:
    """Merge the lines that are one surface (module docstring); repeat until none merge.

    ``m`` ``(6, L)`` line moments, ``first`` / ``last`` ``(L,)`` indices of each line's first /
    last inlier in the valid points ``pts.all_*``, lines sorted by ``first``; ``ranges`` /
    ``angles`` ``(N,)`` the scan (m, NaN = no echo; rad). Returns ``(m, first, last)`` in the
    same form and whether anything merged.
    """
    n_lines = m.shape[1]
    if n_lines < 2:
        return m, first, last, False
    cols = m.T.tolist()
    fl, ll = first.tolist(), last.tolist()
    beam, ax, ay = pts.all_beam.item, pts.all_x.item, pts.all_y.item
    changed = False
    floor_rho, floor_alpha = tol.sigma_rho**2, tol.sigma_alpha**2

    def widened(col: list[float]) -> tuple[float, float, float, float, float]:
        rho, alpha, v_rho, c_ra, v_alpha = _fit(col, tol.sigma_min)
        return rho, alpha, v_rho + floor_rho, c_ra, v_alpha + floor_alpha

    fits = [widened(col) for col in cols]
    while len(cols) > 1:
        best: tuple[float, int, int] | None = None
        for i in range(len(cols)):
            ai = fits[i][1]
            for j in range(i + 1, len(cols)):
                da = abs(_wrap(ai - fits[j][1]))
                da = min(da, math.pi - da)  # normals of one line near the origin may flip
                if da > tol.max_angle or _chi2_one(fits[i], fits[j]) > tol.chi2:
                    continue
                ends = (fl[i], ll[i], fl[j], ll[j])
                score = _pair_score(cols[i], cols[j], ends, beam, ax, ay, ranges, angles, tol)
                if score >= 0.0 and (best is None or score < best[0]):
                    best = (score, i, j)
        if best is None:
            break
        _, i, j = best
        cols[i] = [u + v for u, v in zip(cols[i], cols[j], strict=True)]
        fits[i] = widened(cols[i])
        fl[i], ll[i] = min(fl[i], fl[j]), max(ll[i], ll[j])
        del cols[j], fl[j], ll[j], fits[j]
        order = sorted(range(len(cols)), key=fl.__getitem__)
        cols, fl, ll = [cols[k] for k in order], [fl[k] for k in order], [ll[k] for k in order]
        fits = [fits[k] for k in order]
        changed = True
    if not changed:
        return m, first, last, False
    return (
        np.array(cols, dtype=np.float64).T.copy(),
        np.array(fl, dtype=np.intp),
        np.array(ll, dtype=np.intp),
        True,
    )


def _pair_score(
    ca: list[float],
    cb: list[float],
    ends: tuple[int, int, int, int],
    beam: Callable[[int], int],
    ax: Callable[[int], float],
    ay: Callable[[int], float],
    ranges: np.ndarray,
    angles: np.ndarray,
    tol: Tolerances,
) -> float:
    """The merged rms over the allowed rms (< 1: merge; lower is better), or -1 when the two
    lines (moments ``ca`` / ``cb``; ``ends`` their first / last valid-point indices, ``(first a,
    last a, first b, last b)``) must not merge."""
    fa, la, fb, lb = ends
    sigma_min = tol.sigma_min
    merged = [u + v for u, v in zip(ca, cb, strict=True)]
    n = merged[0]
    pooled = math.sqrt((ca[0] * _rms(ca) ** 2 + cb[0] * _rms(cb) ** 2) / n)
    allowed = tol.rms_ratio * max(pooled, sigma_min)
    ratio = _rms(merged) / allowed
    if not ratio <= 1.0:
        return -1.0
    rho, alpha = _fit(merged, sigma_min)[:2]
    c, s = math.cos(alpha), math.sin(alpha)
    tx, ty = -s, c  # direction along the line
    ta = sorted((ax(fa) * tx + ay(fa) * ty, ax(la) * tx + ay(la) * ty))
    tb = sorted((ax(fb) * tx + ay(fb) * ty, ax(lb) * tx + ay(lb) * ty))
    gap = max(tb[0] - ta[1], ta[0] - tb[1])
    if gap > tol.max_gap:
        return -1.0
    if gap > 0.0:
        lo, hi = (la, fb) if la < fb else (lb, fa)
        k0, k1 = beam(lo) + 1, beam(hi)
        # the tolerance follows the noise the two lines show (3 sigma), never under eps
        closed = _gap_closed(k0, k1, ranges, angles, rho, c, s, 3.0 * pooled, tol)
        if not closed:
            return -1.0
    return ratio


def _gap_closed(
    k0: int,
    k1: int,
    ranges: np.ndarray,
    angles: np.ndarray,
    rho: float,
    c: float,
    s: float,
    noise_tol: float,
    tol: Tolerances,
) -> bool:
    """Whether beams ``k0 .. k1 - 1`` show the line ``x c + y s = rho`` continuing: none reaches
    beyond it or misses it, and no two adjacent ones stop in front of it on one surface (the
    breakpoint rule of the runs). A beam's tolerance is the larger of ``noise_tol`` m and
    ``tol.eps + tol.eps_per_m * range``."""
    inv_sin_lam = 1.0 / math.sin(tol.lam)
    eps, eps_per_m, range_min, gap_sigma = tol.eps, tol.eps_per_m, tol.range_min, tol.gap_sigma
    if k1 <= k0:
        return True  # no beam between them
    dth = abs(float(angles[k0] - angles[k0 - 1]))  # k0 >= 1: a line's last beam comes before it
    before = math.nan  # range of the previous beam when it stopped in front of the line
    width = 0.0  # m, how wide the surface in front seen by the beams so far is
    beyond = False  # the previous beam saw past the line
    for k in range(k0, k1):
        along = math.cos(float(angles[k])) * c + math.sin(float(angles[k])) * s
        if along <= 0.02:
            return False  # the beam runs (almost) parallel to the line or away from it
        r = float(ranges[k])
        if not r >= range_min:  # no echo (NaN) or too near to mean anything
            before = math.nan
            beyond = False
            continue
        offset = r * along - rho  # > 0: beyond the line
        tol_k = max(eps + eps_per_m * rho / along, noise_tol)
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
            if abs(r - before) <= min(r, before) * dth * inv_sin_lam + gap_sigma:
                width += r * dth
                if width >= MIN_OCCLUDER_WIDTH:
                    return False
            else:
                width = r * dth
            before = r
        else:
            before = math.nan
    return True


def _wrap(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi
