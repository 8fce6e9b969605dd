"""Total-least-squares line fits of many point groups at once, from their moments.

A group's moments ``(n, sum x, sum y, sum xx, sum xy, sum yy)`` are additive, so merging two
groups is adding their columns and refitting.
"""

from __future__ import annotations

import math
from functools import cached_property

import numpy as np


def moments(x: np.ndarray, y: np.ndarray, idx: np.ndarray, offset: np.ndarray) -> np.ndarray:
    """``(6, G)`` moments of the groups ``idx[offset[g]:offset[g+1]]`` (all non-empty)."""
    px = x[idx]
    py = y[idx]
    stack = np.empty((6, idx.shape[0]))
    stack[0] = 1.0
    stack[1] = px
    stack[2] = py
    np.multiply(px, px, out=stack[3])
    np.multiply(px, py, out=stack[4])
    np.multiply(py, py, out=stack[5])
    return np.add.reduceat(stack, offset, axis=1)


def label_moments(
    x: np.ndarray,
    y: np.ndarray,
    idx: np.ndarray,
    label: np.ndarray,
    n_groups: int,
    *,
    ends: bool = True,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Moments ``(6, G)`` and first / last point index ``(G,)`` of groups given by labels.

    ``idx`` ``(T,)`` point indices, ``label`` ``(T,)`` their group in ``0..n_groups-1`` (any
    order). Empty groups have zero moments, ``first`` = ``len(x)`` and ``last`` = -1. Without
    ``ends``, ``first`` and ``last`` are empty.
    """
    px = x[idx]
    py = y[idx]
    m = np.empty((6, n_groups))
    m[0] = np.bincount(label, minlength=n_groups)
    m[1] = np.bincount(label, px, n_groups)
    m[2] = np.bincount(label, py, n_groups)
    m[3] = np.bincount(label, px * px, n_groups)
    m[4] = np.bincount(label, px * py, n_groups)
    m[5] = np.bincount(label, py * py, n_groups)
    if not ends:
        e = np.empty(0, dtype=np.intp)
        return m, e, e
    first = np.empty(n_groups, dtype=np.intp)
    first.fill(x.shape[0])
    np.minimum.at(first, label, idx)
    last = np.empty(n_groups, dtype=np.intp)
    last.fill(-1)
    np.maximum.at(last, label, idx)
    return m, first, last


class Fit:
    """TLS fits of ``G`` groups from moments ``(6, G)``.

    ``rho`` (m, >= 0), ``cos``/``sin`` of the normal angle are computed at once; ``alpha`` (rad),
    ``rms`` (m) and the covariance terms on first use.
    """

    def __init__(self, m: np.ndarray) -> None:
        n = m[0]
        inv = 1.0 / np.maximum(n, 1.0)  # an empty group fits the line x = 0
        mx = m[1] * inv
        my = m[2] * inv
        cxx = m[3] * inv - mx * mx
        cxy = m[4] * inv - mx * my
        cyy = m[5] * inv - my * my
        a = 0.5 * np.arctan2(-2.0 * cxy, cyy - cxx)
        c = np.cos(a)
        s = np.sin(a)
        rho = mx * c + my * s
        flip = rho < 0
        np.negative(c, out=c, where=flip)
        np.negative(s, out=s, where=flip)
        np.abs(rho, out=rho)
        self.n = n
        self.rho = rho
        self.cos = c
        self.sin = s
        self._c = (mx, my, cxx, cxy, cyy)

    @cached_property
    def alpha(self) -> np.ndarray:
        """``(G,)`` normal angle in rad, in ``[-pi, pi]``."""
        return np.arctan2(self.sin, self.cos)

    @cached_property
    def _spread(self) -> tuple[np.ndarray, np.ndarray]:
        _, _, cxx, cxy, cyy = self._c
        half = 0.5 * (cxx + cyy)
        rad = np.hypot(0.5 * (cxx - cyy), cxy)
        return half, rad

    @cached_property
    def mean_sq(self) -> np.ndarray:
        """``(G,)`` mean squared orthogonal residual (m^2)."""
        half, rad = self._spread
        return np.maximum(half - rad, 0.0)

    @cached_property
    def rms(self) -> np.ndarray:
        """``(G,)`` rms orthogonal residual (m)."""
        return np.sqrt(self.mean_sq)

    @cached_property
    def s_uu(self) -> np.ndarray:
        """``(G,)`` sum of squared along-line offsets from the centroid (m^2)."""
        half, rad = self._spread
        return self.n * (half + rad)

    @cached_property
    def u_c(self) -> np.ndarray:
        """``(G,)`` centroid position along the line direction ``(-sin, cos)`` (m)."""
        mx, my = self._c[0], self._c[1]
        return my * self.cos - mx * self.sin

    def distance(self, g: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Unsigned distances of points ``(x, y)`` to the lines ``g`` (same shapes)."""
        return np.abs(x * self.cos[g] + y * self.sin[g] - self.rho[g])

    def covariance(self, sigma_min: float) -> np.ndarray:
        """``(G, 2, 2)`` covariance of ``(rho, alpha)`` for isotropic point noise.

        The noise variance is the unbiased residual variance, floored at ``sigma_min**2``.
        """
        n = self.n
        dof = np.maximum(n - 2.0, 1.0)
        var = np.maximum(self.mean_sq * n / dof, sigma_min * sigma_min)
        va = var / np.maximum(self.s_uu, 1e-12)
        cov = np.empty((n.shape[0], 2, 2))
        cov[:, 0, 0] = var / n + self.u_c * self.u_c * va
        cov[:, 0, 1] = self.u_c * va
        cov[:, 1, 0] = cov[:, 0, 1]
        cov[:, 1, 1] = va
        return cov


def wrap(a: np.ndarray) -> np.ndarray:
    """Angles wrapped into ``[-pi, pi)``."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi
