"""Total-least-squares line fits of many point groups at once, from their moments.

A group's moments ``(n, sum x, sum y, sum xx, sum xy, sum yy)`` are additive, so merging two
groups is adding their columns and refitting.
"""

from __future__ import annotations

import math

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


class Fit:
    """TLS fits of ``G`` groups: ``rho``, ``alpha``, ``rms``, ``cos``, ``sin`` ``(G,)``."""

    __slots__ = ("alpha", "cos", "mean_sq", "n", "rho", "rms", "s_uu", "sin", "u_c")

    def __init__(self, m: np.ndarray) -> None:
        n = m[0]
        mx = m[1] / n
        my = m[2] / n
        cxx = m[3] / n - mx * mx
        cxy = m[4] / n - mx * my
        cyy = m[5] / n - my * my
        half = 0.5 * (cxx + cyy)
        rad = np.hypot(0.5 * (cxx - cyy), cxy)
        a = 0.5 * np.arctan2(-2.0 * cxy, cyy - cxx)
        c = np.cos(a)
        s = np.sin(a)
        rho = mx * c + my * s
        neg = rho < 0
        rho = np.abs(rho)
        c = np.where(neg, -c, c)
        s = np.where(neg, -s, s)
        a = np.arctan2(s, c)
        self.n = n
        self.rho = rho
        self.alpha = a
        self.cos = c
        self.sin = s
        self.mean_sq = np.maximum(half - rad, 0.0)
        self.rms = np.sqrt(self.mean_sq)
        self.s_uu = n * (half + rad)  # sum of squared along-line offsets from the centroid
        self.u_c = -mx * s + my * c  # centroid position along the line (m)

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
