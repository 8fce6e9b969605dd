"""Real scans without ground truth: lines per scan and scan-to-scan persistence.

A line of scan ``i`` *persists* when scan ``i + 1`` has a line within 3 deg of its direction,
whose endpoints lie within 6 cm of its (infinite) line and which covers at least 50 % of it: the
matching rule of :mod:`harness.evaluation` (:func:`~harness.evaluation.match_lines`, one to
one, greedy by overlap) with scan ``i``'s lines in the place of the truth. Persistence is counted
over *static* pairs of consecutive scans only: pairs whose median absolute range change (over the
beams valid in both) is at most ``static_tol`` m, so that a moving sensor's new view is not
counted as instability. Persistence = persisted lines / lines of the first scans of static pairs.

Where persistence is lost: the lines that did not persist are grouped by place (midpoints within
:data:`PLACE_RADIUS` m of the first such line of a group), most lost first
(:class:`UnstablePlace`), so a user sees which object in the scene makes lines come and go.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Sequence
from dataclasses import asdict, dataclass, fields
from typing import Any

import numpy as np

from harness.evaluation import json_fields, ratio

#: Pairs of scans whose median |range change| is at most this (m) count as static.
STATIC_TOL = 0.03
#: m, the lines that did not persist are grouped by midpoints this near (see UnstablePlace)
PLACE_RADIUS = 0.3
#: the places kept per capture, most lost lines first
MAX_PLACES = 5


@dataclass(frozen=True)
class UnstablePlace:
    """A place where lines did not persist: midpoints within :data:`PLACE_RADIUS` m of
    ``(x, y)`` (m, sensor frame; the midpoint of the first line lost there)."""

    x: float
    y: float
    lost: int  # lines of the first scans of static pairs that did not persist, here
    seen: int  # lines of the first scans of static pairs, here
    length: float  # m, median length of the lines lost here
    range: float  # m, median distance of their midpoints from the sensor
    first_scan: int  # index (from 0) of the first scan whose line here did not persist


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
    unstable: tuple[UnstablePlace, ...] = ()  # where lines did not persist, most lost first

    @property
    def lines_per_scan(self) -> float:
        return ratio(self.lines, self.scans)

    @property
    def persistence(self) -> float:
        return ratio(self.persisted, self.compared)

    def to_dict(self) -> dict[str, Any]:
        plain = [f.name for f in fields(self) if f.name != "unstable"]
        out = json_fields(self, plain, ("lines_per_scan", "persistence"))
        out["unstable"] = [asdict(p) for p in self.unstable]
        return out


def is_static(r0: np.ndarray, r1: np.ndarray, tol: float = STATIC_TOL) -> bool:
    """Whether two scans ``(N,)`` m (NaN = no echo) look the same: the median absolute range
    change over the beams valid in both is at most ``tol`` m (False when no beam is)."""
    a, b = np.asarray(r0, np.float64), np.asarray(r1, np.float64)
    if a.shape != b.shape:
        return False
    ok = np.isfinite(a) & np.isfinite(b)
    return bool(ok.any() and np.median(np.abs(a[ok] - b[ok])) <= tol)


def persisting(lines: Sequence[Any], next_lines: Sequence[Any]) -> np.ndarray:
    """``(len(lines),)`` bool: which of ``lines`` persist into ``next_lines`` (see the module
    docstring)."""
    from harness.evaluation import match_lines

    out = np.zeros(len(lines), dtype=bool)
    if lines and next_lines:
        out[[m.truth for m in match_lines(next_lines, lines)]] = True
    return out


def persisted_lines(lines: Sequence[Any], next_lines: Sequence[Any]) -> int:
    """How many of ``lines`` persist into ``next_lines`` (see the module docstring)."""
    return int(persisting(lines, next_lines).sum())


def unstable_places(
    mids: np.ndarray,
    lengths: np.ndarray,
    scans: np.ndarray,
    kept: np.ndarray,
    radius: float = PLACE_RADIUS,
    most: int = MAX_PLACES,
) -> tuple[UnstablePlace, ...]:
    """The places where lines did not persist, from the compared lines' midpoints ``(K, 2)``
    m, lengths ``(K,)`` m, scan indices ``(K,)`` and persistence flags ``(K,)`` bool (in stream
    order): each lost line joins the first place whose first lost midpoint lies within
    ``radius`` m, or starts one; the ``most`` places with the most lost lines, in that order."""
    places: list[int] = []  # index of each place's first lost line
    member = np.full(len(kept), -1)
    for i in np.flatnonzero(~kept):
        for k, lead in enumerate(places):
            if math.dist(mids[i], mids[lead]) <= radius:
                member[i] = k
                break
        else:
            member[i] = len(places)
            places.append(int(i))
    out = []
    for k, lead in enumerate(places):
        here = member == k
        near = np.hypot(*(mids - mids[lead]).T) <= radius
        out.append(
            UnstablePlace(
                x=float(mids[lead, 0]),
                y=float(mids[lead, 1]),
                lost=int(here.sum()),
                seen=int((near | here).sum()),
                length=float(np.median(lengths[here])),
                range=float(np.median(np.hypot(*mids[here].T))),
                first_scan=int(scans[lead]),
            )
        )
    out.sort(key=lambda p: (-p.lost, p.first_scan))
    return tuple(out[:most])


def evaluate_sequence(
    scans: Iterable[tuple[np.ndarray, np.ndarray]],
    segment: Callable[[np.ndarray, np.ndarray], Sequence[Any]],
    *,
    file: str = "",
    method: str = "",
    static_tol: float = STATIC_TOL,
) -> RealResult:
    """Segment ``scans`` (``(ranges, angles)`` in stream order) with ``segment`` and count lines
    per scan and persistence over the static pairs, and where lines did not persist."""
    n = lines = pairs = static = 0
    prev: tuple[np.ndarray, Sequence[Any]] | None = None
    mids: list[np.ndarray] = []  # per compared line: midpoint, length, scan index, persisted
    lengths: list[float] = []
    where: list[int] = []
    kept: list[np.ndarray] = []
    for ranges, angles in scans:
        out = segment(ranges, angles)
        n += 1
        lines += len(out)
        if prev is not None:
            pairs += 1
            if is_static(prev[0], ranges, static_tol):
                static += 1
                if prev[1]:
                    ends = np.array([(ln.start, ln.end) for ln in prev[1]], np.float64)
                    mids.append(ends.mean(axis=1))
                    lengths.extend(np.hypot(*(ends[:, 1] - ends[:, 0]).T))
                    where.extend([n - 2] * len(prev[1]))  # the index of the earlier scan
                    kept.append(persisting(prev[1], out))
        prev = (ranges, out)
    flags = np.concatenate(kept) if kept else np.zeros(0, dtype=bool)
    places = (
        unstable_places(np.concatenate(mids), np.array(lengths), np.array(where), flags)
        if not flags.all()
        else ()
    )
    compared, persisted = len(flags), int(flags.sum())
    return RealResult(file, method, n, lines, pairs, static, compared, persisted, places)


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
    for r in results:
        if r.unstable:
            rows.append(f"where lines come and go ({r.method}, {r.file}):")
        for p in r.unstable[:3]:
            rows.append(
                f"  at ({p.x:.2f}, {p.y:.2f}) m, {p.range:.2f} m away: {p.lost} of {p.seen} lines "
                f"did not persist ({p.length:.2f} m long; first in scan {p.first_scan})"
            )
    return "\n".join(rows)
