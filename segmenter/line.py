"""The extracted line segment: normal form, covariance, endpoints, inliers."""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, fields
from typing import NamedTuple

import numpy as np


@dataclass(frozen=True, eq=False, slots=True)
class Line:
    """One line segment in the sensor frame (x forward, y left; metres, radians).

    The infinite line is ``x * cos(alpha) + y * sin(alpha) = rho`` with ``rho >= 0`` and
    ``alpha`` in ``(-pi, pi]``. ``start`` / ``end`` are the projections onto that line of the
    first / last inlier in beam order. ``covariance`` is the ``(2, 2)`` covariance of
    ``(rho, alpha)`` in ``[m^2, m*rad; m*rad, rad^2]``. ``rms`` is the rms orthogonal distance
    of the ``n_inliers`` inliers to the line (m); ``first_beam`` / ``last_beam`` index the input
    arrays.
    """

    start: tuple[float, float]
    end: tuple[float, float]
    rho: float
    alpha: float
    covariance: np.ndarray
    n_inliers: int
    rms: float
    first_beam: int
    last_beam: int

    @property
    def length(self) -> float:
        """Distance from ``start`` to ``end`` in metres."""
        return math.hypot(self.end[0] - self.start[0], self.end[1] - self.start[1])

    def to_dict(self) -> dict[str, object]:
        """JSON-ready fields (floats and lists)."""
        return {
            "start": [self.start[0], self.start[1]],
            "end": [self.end[0], self.end[1]],
            "rho": self.rho,
            "alpha": self.alpha,
            "covariance": self.covariance.tolist(),
            "n_inliers": self.n_inliers,
            "rms": self.rms,
            "first_beam": self.first_beam,
            "last_beam": self.last_beam,
            "length": self.length,
        }


_new = object.__new__
_SETTERS = tuple(getattr(Line, f.name).__set__ for f in fields(Line))


def make_line(
    start: tuple[float, float],
    end: tuple[float, float],
    rho: float,
    alpha: float,
    covariance: np.ndarray,
    n_inliers: int,
    rms: float,
    first_beam: int,
    last_beam: int,
) -> Line:
    """The same as ``Line(...)`` (fields in order), about twice as fast: the segmenters build
    tens per scan. The slots are filled directly, which the frozen ``__init__`` also does."""
    ln = _new(Line)
    s0, s1, s2, s3, s4, s5, s6, s7, s8 = _SETTERS
    s0(ln, start)
    s1(ln, end)
    s2(ln, rho)
    s3(ln, alpha)
    s4(ln, covariance)
    s5(ln, n_inliers)
    s6(ln, rms)
    s7(ln, first_beam)
    s8(ln, last_beam)
    return ln


def lines_of_rows(
    rows: Iterable[Sequence[float]],
    ints: Iterable[Sequence[int]],
    covariances: Iterable[np.ndarray],
) -> list[Line]:
    """:func:`make_line` for each line of the kernel's rows, as lists: ``rows`` ``[start x,
    start y, end x, end y, rho, alpha, rms]`` (m, rad), ``ints`` ``[n_inliers, first_beam,
    last_beam]``, ``covariances`` ``(2, 2)`` each, of equal lengths. The call per line is
    inlined (a scan's 8 lines at 271 beams: 6.7 us against 8.2 us through :func:`make_line`)."""
    s0, s1, s2, s3, s4, s5, s6, s7, s8 = _SETTERS
    out: list[Line] = []
    append = out.append
    for (sx, sy, ex, ey, rho, alpha, rms), (n, first, last), c in zip(
        rows, ints, covariances, strict=False
    ):
        ln = _new(Line)
        s0(ln, (sx, sy))
        s1(ln, (ex, ey))
        s2(ln, rho)
        s3(ln, alpha)
        s4(ln, c)
        s5(ln, n)
        s6(ln, rms)
        s7(ln, first)
        s8(ln, last)
        append(ln)
    return out


class LineRows(NamedTuple):
    """A scan's lines as the kernels give them, one row each, in beam order: ``rows`` ``(K,
    7)`` float64 ``[start x, start y, end x, end y, rho, alpha, rms]`` (m, rad), ``ints`` ``(K,
    3)`` int64 ``[n_inliers, first_beam, last_beam]``, ``cov`` ``(K, 2, 2)`` float64, the
    covariance of ``(rho, alpha)``. What a daemon packs without a :class:`Line` per line."""

    rows: np.ndarray
    ints: np.ndarray
    cov: np.ndarray

    @classmethod
    def empty(cls) -> LineRows:
        return cls(np.empty((0, 7)), np.empty((0, 3), dtype=np.int64), np.empty((0, 2, 2)))

    def lines(self) -> list[Line]:
        """The :class:`Line` objects (each covariance a view into ``cov``)."""
        return lines_of_rows(self.rows.tolist(), self.ints.tolist(), self.cov)

    def reversed(self, n_beams: int) -> LineRows:
        """The same lines for the scan's beams in the other order (``n_beams`` of them): the
        last line first, start and end swapped, beam ``b`` now ``n_beams - 1 - b``; C-contiguous
        arrays, as the kernels give them."""
        rows = np.ascontiguousarray(self.rows[::-1][:, [2, 3, 0, 1, 4, 5, 6]])
        last = n_beams - 1
        back = self.ints[::-1]
        ints = np.stack((back[:, 0], last - back[:, 2], last - back[:, 1]), axis=1)
        return LineRows(rows, ints, np.ascontiguousarray(self.cov[::-1]))
