"""Total-least-squares line fits from moments, one line at a time (compiled kernel pieces).

A line's moments ``(n, sum x, sum y, sum xx, sum xy, sum yy)`` are additive, so merging two
lines is adding their moments and refitting. Moments of ``L`` lines are a ``(L, 6)`` array.
"""

from __future__ import annotations

import math

import numpy as np

from scanseg.jit import kernel

#: lines as the kernels pass them on: moments ``(L, 6)``, first / last inlier index ``(L,)``
LineArrays = tuple[np.ndarray, np.ndarray, np.ndarray]
#: points as the kernels take them: ``(x, y, r, theta, beam)``, each ``(P,)`` (m, m, m, rad, index)
PointArrays = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]
#: a scan's beams: ``(ranges, angles, cos, sin)``, each ``(N,)`` (m, NaN = no echo; rad; the
#: angles' cosine and sine)
BeamArrays = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]


@kernel
def hypot(a: float, b: float) -> float:
    """``sqrt(a^2 + b^2)`` by the correctly rounded operations only, so compiled and plain
    Python give the same float (Python's ``math.hypot`` and C's differ in the last bit)."""
    return math.sqrt(a * a + b * b)


@kernel
def centred(
    n: float, sx: float, sy: float, sxx: float, sxy: float, syy: float
) -> tuple[float, float, float, float, float]:
    """``(mean x, mean y, cxx, cxy, cyy)`` of one line's moments (m, m^2); an empty line
    counts as one point at the origin."""
    inv = 1.0 / max(n, 1.0)
    mx = sx * inv
    my = sy * inv
    return mx, my, sxx * inv - mx * mx, sxy * inv - mx * my, syy * inv - my * my


@kernel
def fit_row(m: np.ndarray) -> tuple[float, float, float, float, float, float, float, float]:
    """TLS fit of one line's moments ``m`` ``(6,)``: ``(cos, sin, rho, mx, my, cxx, cxy, cyy)``
    with the normal ``(cos, sin)`` and ``rho >= 0`` (m)."""
    mx, my, cxx, cxy, cyy = centred(m[0], m[1], m[2], m[3], m[4], m[5])
    a = math.atan2(-2.0 * cxy, cyy - cxx) * 0.5
    c = math.cos(a)
    s = math.sin(a)
    rho = mx * c + my * s
    if rho < 0.0:
        c = -c
        s = -s
        rho = -rho
    return c, s, rho, mx, my, cxx, cxy, cyy


@kernel
def fit_lines(m: np.ndarray) -> np.ndarray:
    """``(L, 3)`` ``(cos, sin, rho)`` of the TLS fits of moments ``m`` ``(L, 6)``."""
    out = np.empty((m.shape[0], 3))
    for j in range(m.shape[0]):
        c, s, rho, _, _, _, _, _ = fit_row(m[j])
        out[j, 0] = c
        out[j, 1] = s
        out[j, 2] = rho
    return out


@kernel
def spread(cxx: float, cxy: float, cyy: float) -> tuple[float, float]:
    """``(half, rad)``: the centred scatter's eigenvalues are ``half -+ rad`` (m^2)."""
    return 0.5 * (cxx + cyy), hypot(0.5 * (cxx - cyy), cxy)


@kernel
def rss_of(m: np.ndarray) -> float:
    """Residual sum of squares (m^2) of the TLS fit of moments ``m`` ``(6,)``."""
    _, _, cxx, cxy, cyy = centred(m[0], m[1], m[2], m[3], m[4], m[5])
    half, rad = spread(cxx, cxy, cyy)
    return max(half - rad, 0.0) * m[0]


@kernel
def rms_of(m: np.ndarray) -> float:
    """rms orthogonal residual (m) of the TLS fit of moments ``m`` ``(6,)``."""
    _, _, cxx, cxy, cyy = centred(m[0], m[1], m[2], m[3], m[4], m[5])
    half, rad = spread(cxx, cxy, cyy)
    return math.sqrt(max(half - rad, 0.0))


@kernel
def fit_cov(
    m: np.ndarray, sigma_min: float
) -> tuple[float, float, float, float, float, float, float]:
    """Fit and covariance of one line's moments ``m`` ``(6,)``: ``(cos, sin, rho, rms, var rho,
    cov rho alpha, var alpha)``, for isotropic point noise whose variance is the unbiased
    residual variance floored at ``sigma_min**2`` (m, rad)."""
    n = m[0]
    c, s, rho, mx, my, cxx, cxy, cyy = fit_row(m)
    half, rad = spread(cxx, cxy, cyy)
    ms = max(half - rad, 0.0)
    dof = max(n - 2.0, 1.0)
    var = max(ms * n / dof, sigma_min * sigma_min)
    va = var / max(n * (half + rad), 1e-12)
    u_c = my * c - mx * s  # the centroid along the line direction (-sin, cos)
    return c, s, rho, math.sqrt(ms), var / n + u_c * u_c * va, u_c * va, va


@kernel
def add_point(m: np.ndarray, x: float, y: float, sign: float) -> None:
    """Add (``sign`` 1) or remove (-1) the point ``(x, y)`` to / from moments ``m`` ``(6,)``."""
    m[0] += sign
    m[1] += sign * x
    m[2] += sign * y
    m[3] += sign * (x * x)
    m[4] += sign * (x * y)
    m[5] += sign * (y * y)


@kernel
def moments_of(x: np.ndarray, y: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """``(6,)`` moments of the points ``idx`` of ``(x, y)``, summed in that order."""
    m = np.zeros(6)
    for k in range(idx.shape[0]):
        add_point(m, x[idx[k]], y[idx[k]], 1.0)
    return m
