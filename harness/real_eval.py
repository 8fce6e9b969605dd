"""Real scans without ground truth: lines per scan and scan-to-scan persistence.

A line of scan ``i`` *persists* when scan ``i + 1`` has a line within 3 deg of its direction,
whose endpoints lie within 6 cm of its (infinite) line and which covers at least 50 % of it: the
matching rule of :mod:`harness.evaluation` (:func:`~harness.evaluation.match_lines`, one to
one, greedy by overlap) with scan ``i``'s lines in the place of the truth. Persistence is counted
over *static* pairs of consecutive scans only: pairs whose median absolute range change (over the
beams valid in both) is at most ``static_tol`` m, so that a moving sensor's new view is not
counted as instability. Persistence = persisted lines / lines of the first scans of static pairs.

*In motion*: when the capture logs the sensor's pose with each scan (a CARMEN log's laser
pose), the other pairs are compared too. Scan ``i``'s lines are moved into scan ``i + 1``'s
frame by the two poses, and a line is compared only when scan ``i + 1`` has it in view: at least
:data:`IN_VIEW` of the points along it lie inside its field of view and are not hidden (their
beam does not end nearer than the point by more than :data:`VIEW_TOL` m plus
:data:`VIEW_TOL_PER_M` of the range). The same rule then says whether it persists. A beam that
passes the moved line and ends behind it does not hide it, so pose errors count as lost lines:
the figure is a bound from below on the segmenter's own steadiness.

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
#: in motion: the share of a line's points the next scan must still see for it to be compared
IN_VIEW = 0.9
#: m, and m per m of range: a point of a line is hidden when its beam ends this much nearer
VIEW_TOL = 0.06
VIEW_TOL_PER_M = 0.01
#: points sampled along a line for the in-view test
VIEW_SAMPLES = 11

#: a sensor pose: x m, y m, heading rad (a capture's world frame)
Pose = tuple[float, float, float]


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
    moving_pairs: int = 0  # pairs that are not static, both scans with a pose
    moving_compared: int = 0  # lines of their first scans that the next scan has in view
    moving_persisted: int = 0  # of those, lines that persist into the next scan

    @property
    def lines_per_scan(self) -> float:
        return ratio(self.lines, self.scans)

    @property
    def persistence(self) -> float:
        return ratio(self.persisted, self.compared)

    @property
    def persistence_moving(self) -> float:
        """Persistence in motion (see the module docstring); NaN without such pairs."""
        return ratio(self.moving_persisted, self.moving_compared)

    def to_dict(self) -> dict[str, Any]:
        plain = [f.name for f in fields(self) if f.name != "unstable"]
        out = json_fields(self, plain, ("lines_per_scan", "persistence", "persistence_moving"))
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


def in_frame(ends: np.ndarray, pose: Pose, other: Pose) -> np.ndarray:
    """Points ``(..., 2)`` m in the frame of a sensor at ``pose`` -> the same points in the frame
    of a sensor at ``other``."""
    x0, y0, t0 = pose
    x1, y1, t1 = other
    c0, s0, c1, s1 = math.cos(t0), math.sin(t0), math.cos(t1), math.sin(t1)
    dx = x0 - x1 + c0 * ends[..., 0] - s0 * ends[..., 1]
    dy = y0 - y1 + s0 * ends[..., 0] + c0 * ends[..., 1]
    return np.stack((c1 * dx + s1 * dy, c1 * dy - s1 * dx), axis=-1)


def share_in_view(ends: np.ndarray, ranges: np.ndarray, angles: np.ndarray) -> np.ndarray:
    """``(K,)``: for segments ``ends`` ``(K, 2, 2)`` m (sensor frame), the share of
    :data:`VIEW_SAMPLES` points along each that a scan (``ranges`` ``(N,)`` m, NaN = no echo,
    ``angles`` ``(N,)`` rad, evenly spaced) has in view: the point's bearing lies within the
    scan's beams and the nearest beam does not end more than :data:`VIEW_TOL` m +
    :data:`VIEW_TOL_PER_M` x range nearer than it (no echo hides nothing)."""
    n = angles.shape[0]
    if ends.shape[0] == 0 or n < 2:
        return np.zeros(ends.shape[0])
    f = np.linspace(0.0, 1.0, VIEW_SAMPLES)[None, :, None]
    pts = ends[:, None, 0, :] * (1.0 - f) + ends[:, None, 1, :] * f  # (K, S, 2)
    dist = np.hypot(pts[..., 0], pts[..., 1])
    inc = float(angles[1] - angles[0])
    turn = np.arctan2(pts[..., 1], pts[..., 0]) - angles[0]
    turn = np.mod(turn, 2 * math.pi) if inc > 0 else -np.mod(-turn, 2 * math.pi)
    beam = np.rint(turn / inc)
    inside = (beam >= 0) & (beam <= n - 1)
    seen = ranges[np.where(inside, beam, 0).astype(np.intp)]
    with np.errstate(invalid="ignore"):
        hidden = seen < dist - (VIEW_TOL + VIEW_TOL_PER_M * dist)
    return (inside & ~hidden).mean(axis=1)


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
    """Segment ``scans`` (``(ranges, angles)`` or ``(ranges, angles, pose)`` in stream order,
    ``pose`` a :data:`Pose` or ``None``) with ``segment`` and count lines per scan, persistence
    over the static pairs and where lines did not persist, and persistence in motion over the
    other pairs whose scans both have a pose."""
    n = lines = pairs = static = 0
    moving = moving_compared = moving_persisted = 0
    prev: tuple[np.ndarray, Sequence[Any], Pose | None] | None = None
    mids: list[np.ndarray] = []  # per compared line: midpoint, length, scan index, persisted
    lengths: list[float] = []
    where: list[int] = []
    kept: list[np.ndarray] = []
    for ranges, angles, *more in scans:
        pose = more[0] if more else None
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
            elif prev[2] is not None and pose is not None:
                moving += 1
                seen = _moved_into_view(prev[1], prev[2], pose, ranges, angles)
                moving_compared += len(seen)
                moving_persisted += int(persisting(seen, out).sum())
        prev = (ranges, out, pose)
    flags = np.concatenate(kept) if kept else np.zeros(0, dtype=bool)
    places = (
        unstable_places(np.concatenate(mids), np.array(lengths), np.array(where), flags)
        if not flags.all()
        else ()
    )
    compared, persisted = len(flags), int(flags.sum())
    return RealResult(
        file,
        method,
        n,
        lines,
        pairs,
        static,
        compared,
        persisted,
        places,
        moving,
        moving_compared,
        moving_persisted,
    )


@dataclass(frozen=True)
class _Segment:
    """A line's end points only (m), all the matching rule reads."""

    start: tuple[float, float]
    end: tuple[float, float]


def _moved_into_view(
    lines: Sequence[Any], pose: Pose, other: Pose, ranges: np.ndarray, angles: np.ndarray
) -> list[_Segment]:
    """``lines`` of a scan taken at ``pose``, in the frame of the scan at ``other``
    (``ranges``, ``angles``), those of them that scan has in view (:func:`share_in_view`)."""
    if not lines:
        return []
    ends = in_frame(np.array([(ln.start, ln.end) for ln in lines], np.float64), pose, other)
    keep = share_in_view(ends, np.asarray(ranges, np.float64), np.asarray(angles)) >= IN_VIEW
    return [_Segment(tuple(e[0]), tuple(e[1])) for e in ends[keep].tolist()]


def format_real(results: Sequence[RealResult]) -> str:
    """The real-data table: per capture and method, lines per scan and persistence."""
    motion = any(r.moving_pairs for r in results)
    head = (
        f"{'method':<12} {'scans':>5} {'lines/scan':>10} {'static pairs':>12} "
        f"{'persistence':>11}" + (f" {'in motion':>9}" if motion else "") + "  capture"
    )
    rows = [
        "real captures (no ground truth): lines per scan; persistence = share of lines that the "
        "next scan has again (3 deg, 6 cm, 50 % overlap), over static pairs of scans",
        head,
    ]
    if motion:
        rows.insert(
            1,
            "in motion: the same over the other pairs, lines moved by the logged poses, those "
            "the next scan has in view",
        )

    def fmt(v: float, digits: int) -> str:
        return "-" if math.isnan(v) else f"{v:.{digits}f}"

    for r in results:
        more = f" {fmt(r.persistence_moving, 3):>9}" if motion else ""
        rows.append(
            f"{r.method:<12} {r.scans:>5} {fmt(r.lines_per_scan, 2):>10} "
            f"{f'{r.static_pairs}/{r.pairs}':>12} {fmt(r.persistence, 3):>11}{more}  {r.file}"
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
