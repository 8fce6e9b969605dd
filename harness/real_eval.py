"""Real scans without ground truth: lines per scan and scan-to-scan persistence.

A line of scan ``i`` *persists* when scan ``i + 1`` has a line within 3 deg of its direction,
whose endpoints lie within 6 cm of its (infinite) line and which covers at least 50 % of it: the
matching rule of :mod:`harness.evaluation` (:func:`~harness.evaluation.match_lines`, one to
one, greedy by overlap) with scan ``i``'s lines in the place of the truth. Persistence is counted
over *static* pairs of consecutive scans only: pairs whose median absolute range change (over the
beams valid in both) is at most ``static_tol`` m, so that a moving sensor's new view is not
counted as instability. Persistence = persisted lines / lines of the first scans of static pairs.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from harness.evaluation import json_fields, ratio

#: Pairs of scans whose median |range change| is at most this (m) count as static.
STATIC_TOL = 0.03


@dataclass(frozen=True)
class RealResult:
    """One method over one capture (counts; ratios derived)."""

    file: str
    method: str
    scans: int
    lines: int  # lines of all scans
    pairs: int  # consecutive pairs of scans
    static_pairs: int
    compared: int  # lines of the first scan of the static pairs
    persisted: int  # of those, lines that persist into the next scan

    @property
    def lines_per_scan(self) -> float:
        return ratio(self.lines, self.scans)

    @property
    def persistence(self) -> float:
        return ratio(self.persisted, self.compared)

    def to_dict(self) -> dict[str, Any]:
        plain = [f.name for f in fields(self)]
        return json_fields(self, plain, ("lines_per_scan", "persistence"))


def is_static(r0: np.ndarray, r1: np.ndarray, tol: float = STATIC_TOL) -> bool:
    """Whether two scans ``(N,)`` m (NaN = no echo) look the same: the median absolute range
    change over the beams valid in both is at most ``tol`` m (False when no beam is)."""
    a, b = np.asarray(r0, np.float64), np.asarray(r1, np.float64)
    if a.shape != b.shape:
        return False
    ok = np.isfinite(a) & np.isfinite(b)
    return bool(ok.any() and np.median(np.abs(a[ok] - b[ok])) <= tol)


def persisted_lines(lines: Sequence[Any], next_lines: Sequence[Any]) -> int:
    """How many of ``lines`` persist into ``next_lines`` (see the module docstring)."""
    from harness.evaluation import match_lines

    if not lines or not next_lines:
        return 0
    return len(match_lines(next_lines, lines))


def evaluate_sequence(
    scans: Iterable[tuple[np.ndarray, np.ndarray]],
    segment: Callable[[np.ndarray, np.ndarray], Sequence[Any]],
    *,
    file: str = "",
    method: str = "",
    static_tol: float = STATIC_TOL,
) -> RealResult:
    """Segment ``scans`` (``(ranges, angles)`` in stream order) with ``segment`` and count lines
    per scan and persistence over the static pairs."""
    n = lines = pairs = static = compared = persisted = 0
    prev: tuple[np.ndarray, Sequence[Any]] | None = None
    for ranges, angles in scans:
        out = segment(ranges, angles)
        n += 1
        lines += len(out)
        if prev is not None:
            pairs += 1
            if is_static(prev[0], ranges, static_tol):
                static += 1
                compared += len(prev[1])
                persisted += persisted_lines(prev[1], out)
        prev = (ranges, out)
    return RealResult(file, method, n, lines, pairs, static, compared, persisted)


def format_real(results: Sequence[RealResult]) -> str:
    """The real-data table: per capture and method, lines per scan and persistence."""
    head = (
        f"{'method':<12} {'scans':>5} {'lines/scan':>10} {'static pairs':>12} "
        f"{'persistence':>11}  capture"
    )
    rows = [
        "real captures (no ground truth): lines per scan; persistence = share of lines that the "
        "next scan has again (3 deg, 6 cm, 50 % overlap), over static pairs of scans",
        head,
    ]
    for r in results:
        pers = "-" if math.isnan(r.persistence) else f"{r.persistence:.3f}"
        lps = "-" if math.isnan(r.lines_per_scan) else f"{r.lines_per_scan:.2f}"
        rows.append(
            f"{r.method:<12} {r.scans:>5} {lps:>10} {f'{r.static_pairs}/{r.pairs}':>12} "
            f"{pers:>11}  {r.file}"
        )
    return "\n".join(rows)
