"""Total-least-squares line fits of many point groups at once, from their moments.

A group's moments ``(n, sum x, sum y, sum xx, sum xy, sum yy)`` are additive, so merging two
groups is adding their columns and refitting.
"""

from __future__ import annotations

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


def _const(v: float) -> np.ndarray:
    """A read-only 0-d float64 array: as an operand it costs less than a Python float."""
    a = np.array(v)
    a.setflags(write=False)
    return a


_ZERO = _const(0.0)
_HALF = _const(0.5)
_ONE = _const(1.0)
_MINUS_ONE = _const(-1.0)
_MINUS_TWO = _const(-2.0)
_TWO = _const(2.0)
_TINY = _const(1e-12)


class Fit:
    """TLS fits of ``G`` groups from moments ``(6, G)``.

    ``rho`` (m, >= 0), ``cos``/``sin`` of the normal angle are computed at once; ``alpha`` (rad),
    ``rms`` (m) and the covariance terms on first use (then kept).
    """

    __slots__ = ("_alpha", "_c", "_cov", "_ms", "_rms", "_spread", "cos", "n", "rho", "sin")

    def __init__(self, m: np.ndarray) -> None:
        # plain ufunc calls on whole arrays, constants as 0-d arrays: the same float64 loops as
        # with Python floats or in-place operators, each call cheaper (no scalar conversion)
        n = m[0]
        inv = _ONE / np.maximum(n, _ONE)  # an empty group fits the line x = 0
        e = m[1:] * inv  # mx, my, <xx>, <xy>, <yy>
        mx = e[0]
        my = e[1]
        cxx = e[2] - mx * mx
        cxy = e[3] - mx * my
        cyy = e[4] - my * my
        a = np.arctan2(_MINUS_TWO * cxy, cyy - cxx) * _HALF
        c = np.cos(a)
        s = np.sin(a)
        rho = mx * c + my * s
        sign = np.where(rho < _ZERO, _MINUS_ONE, _ONE)  # exact negation where rho < 0
        c = c * sign
        s = s * sign
        rho = np.abs(rho)
        self.n = n
        self.rho = rho
        self.cos = c
        self.sin = s
        self._c = (mx, my, cxx, cxy, cyy)
        self._alpha: np.ndarray | None = None
        self._spread: tuple[np.ndarray, np.ndarray] | None = None
        self._ms: np.ndarray | None = None
        self._rms: np.ndarray | None = None
        self._cov: tuple[float, tuple[np.ndarray, np.ndarray, np.ndarray]] | None = None

    @property
    def alpha(self) -> np.ndarray:
        """``(G,)`` normal angle in rad, in ``[-pi, pi]``."""
        if self._alpha is None:
            self._alpha = np.arctan2(self.sin, self.cos)
        return self._alpha

    def _half_rad(self) -> tuple[np.ndarray, np.ndarray]:
        if self._spread is None:
            _, _, cxx, cxy, cyy = self._c
            half = _HALF * (cxx + cyy)
            rad = np.hypot(_HALF * (cxx - cyy), cxy)
            self._spread = (half, rad)
        return self._spread

    @property
    def mean_sq(self) -> np.ndarray:
        """``(G,)`` mean squared orthogonal residual (m^2)."""
        if self._ms is None:
            half, rad = self._half_rad()
            self._ms = np.maximum(half - rad, _ZERO)
        return self._ms

    @property
    def rms(self) -> np.ndarray:
        """``(G,)`` rms orthogonal residual (m)."""
        if self._rms is None:
            self._rms = np.sqrt(self.mean_sq)
        return self._rms

    @property
    def u_c(self) -> np.ndarray:
        """``(G,)`` centroid position along the line direction ``(-sin, cos)`` (m)."""
        mx, my = self._c[0], self._c[1]
        return my * self.cos - mx * self.sin

    def distance(self, g: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Unsigned distances of points ``(x, y)`` to the lines ``g`` (same shapes)."""
        return np.abs(x * self.cos[g] + y * self.sin[g] - self.rho[g])

    def cov_terms(self, sigma_min: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(var rho, cov rho alpha, var alpha)``, each ``(G,)``, as in :meth:`covariance`."""
        got = self._cov
        if got is not None and got[0] == sigma_min:
            return got[1]
        n = self.n
        half, rad = self._half_rad()
        dof = np.maximum(n - _TWO, _ONE)
        var = np.maximum(self.mean_sq * n / dof, sigma_min * sigma_min)
        va = var / np.maximum(n * (half + rad), _TINY)
        u_c = self.u_c
        c01 = u_c * va
        c00 = var / n + u_c * u_c * va
        terms = (c00, c01, va)
        self._cov = (sigma_min, terms)
        return terms

    def covariance(self, sigma_min: float) -> np.ndarray:
        """``(G, 2, 2)`` covariance of ``(rho, alpha)`` for isotropic point noise.

        The noise variance is the unbiased residual variance, floored at ``sigma_min**2``.
        """
        c00, c01, c11 = self.cov_terms(sigma_min)
        cov = np.empty((c00.shape[0], 2, 2))
        flat = cov.reshape(-1, 4).T
        flat[0] = c00
        flat[1] = c01
        flat[2] = c01
        flat[3] = c11
        return cov
