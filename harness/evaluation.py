"""Accuracy of extracted lines against ground truth (pure numpy, no I/O).

The rule (issue 7), with the numbers of :class:`MatchRule`:

* A true segment (a visible run of one wall, e.g. a :class:`fakesensor.scene.TrueSegment`) is
  *expected* when it was measured by at least 8 beams at 0.5 deg, a count scaled with the angular
  step and never under 6 (6 at 1 deg, 8 at 0.5 deg, 16 at 0.25 deg), and is at least 0.4 m long.
* Extracted segments shorter than 0.25 m are not counted at all.
* An extracted segment *matches* an expected true segment when their directions differ by at most
  3 deg, both extracted endpoints lie within 6 cm of the true (infinite) line, and they overlap on
  at least 50 % of the true segment (overlap measured along the true segment, between the
  projections of the extracted endpoints and the true endpoints).
* Matching is one-to-one, greedy by overlap (largest overlap fraction first), with one
  exception: a visible run of a wall is also found by a line already matched to another visible
  run of the *same* wall (the two split by an occluder in front, a chair leg, a post) when it
  passes the tests above for that run too. One wall, one line: a line across a thin occluder is
  the wall a localizer wants, and a sensor cannot tell a one-beam occluder from a spurious
  return. Runs of different walls (two walls in line with a doorway between) never share a line.
* An unmatched extracted segment that lies on true segments that are *not* expected (real wall
  pieces too short or too sparse: the direction and endpoint tests as above, and together they
  cover at least half of the extracted segment) is not counted either.
* TruePos = matched / expected; FalsePos = (counted - matched) / counted (Nguyen et al. 2005).

Per match: the angle error (deg, between the directions) and the offset error (m, distance of
the extracted segment's midpoint from the true line). The paper's metric: the mean orthogonal
distance (m) of the measured points of each extracted line -- its inliers among the valid beams
``first_beam .. last_beam`` -- to that line's ``(rho, alpha)`` (see :func:`point_distances`).

Over a suite, :class:`Tally` sums counts (totals: sum matched / sum expected, never a mean of
per-scan ratios).
"""

from __future__ import annotations

import math
from collections.abc import Hashable, Iterable, Sequence
from dataclasses import dataclass, fields
from typing import Any, Protocol

import numpy as np

from segmenter.errors import SegmenterError


class SegmentLike(Protocol):
    """What extracted and true segments both have: their end points (m, sensor frame)."""

    @property
    def start(self) -> tuple[float, float]: ...
    @property
    def end(self) -> tuple[float, float]: ...


class LineLike(SegmentLike, Protocol):
    """What evaluation reads of an extracted line (:class:`segmenter.Line` has it all)."""

    @property
    def rho(self) -> float: ...
    @property
    def alpha(self) -> float: ...
    @property
    def first_beam(self) -> int: ...
    @property
    def last_beam(self) -> int: ...


class TruthLike(SegmentLike, Protocol):
    """What evaluation reads of a true segment (:class:`fakesensor.scene.TrueSegment`)."""

    @property
    def n_beams(self) -> int: ...


def ratio(num: float, den: float) -> float:
    """``num / den``; NaN when ``den`` is 0 (nothing to divide by)."""
    return num / den if den else math.nan


def json_fields(obj: object, plain: Sequence[str], derived: Sequence[str]) -> dict[str, Any]:
    """``{name: getattr(obj, name)}`` for JSON: the ``plain`` names as they are, the ``derived``
    ones as floats with NaN as ``None`` (JSON has no NaN); in the order given."""
    out: dict[str, Any] = {name: getattr(obj, name) for name in plain}
    for name in derived:
        v = float(getattr(obj, name))
        out[name] = None if math.isnan(v) else v
    return out


@dataclass(frozen=True)
class MatchRule:
    """The matching rule's numbers (m, deg, counts at ``reference_step_deg``)."""

    angle_tol_deg: float = 3.0
    dist_tol: float = 0.06
    min_overlap: float = 0.5
    min_true_length: float = 0.4
    min_true_beams: int = 8
    reference_step_deg: float = 0.5
    min_true_beams_floor: int = 6
    min_extracted_length: float = 0.25
    #: 1: a line matched to a visible run of a wall also finds the wall's other runs it covers
    same_wall_runs: int = 1
    range_min: float = 0.05
    range_max: float = 20.0

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
                raise SegmenterError(f"match rule {f.name}={v!r} must be a finite number")
            if v < 0:
                raise SegmenterError(f"match rule {f.name}={v!r} must be >= 0")
        if not 0.0 < self.min_overlap <= 1.0:
            raise SegmenterError("min_overlap must be in (0, 1]")
        if self.reference_step_deg <= 0:
            raise SegmenterError("reference_step_deg must be > 0")

    def min_beams(self, angle_increment: float) -> int:
        """Beams an expected true segment needs at a step of ``angle_increment`` rad."""
        step = math.degrees(abs(angle_increment))
        if not step > 0:
            raise SegmenterError(f"angle increment must be non-zero, got {angle_increment}")
        scaled = round(self.min_true_beams * self.reference_step_deg / step)
        return max(self.min_true_beams_floor, scaled)

    def is_expected(self, truth: TruthLike, angle_increment: float) -> bool:
        return (
            truth.n_beams >= self.min_beams(angle_increment)
            and _length(truth.start, truth.end) >= self.min_true_length
        )


DEFAULT_RULE = MatchRule()


@dataclass(frozen=True)
class Match:
    """Extracted line ``line`` (index) matched to true segment ``truth`` (index)."""

    line: int
    truth: int
    overlap: float  # fraction of the true segment covered
    angle_error_deg: float
    offset_error: float  # m


@dataclass(frozen=True)
class ScanScore:
    """The outcome of one scan. Indices refer to the ``lines`` / ``truths`` given."""

    matches: tuple[Match, ...]
    expected: tuple[int, ...]  # true segments that count
    counted: tuple[int, ...]  # extracted lines that count (long enough, not on a minor piece)
    ignored: tuple[int, ...]  # unmatched lines on a true piece too short or sparse
    short: tuple[int, ...]  # lines under min_extracted_length
    point_distance_sum: float  # m, paper metric numerator
    n_points: int  # paper metric denominator

    @property
    def false_positives(self) -> tuple[int, ...]:
        matched = {m.line for m in self.matches}
        return tuple(i for i in self.counted if i not in matched)

    @property
    def missed(self) -> tuple[int, ...]:
        matched = {m.truth for m in self.matches}
        return tuple(i for i in self.expected if i not in matched)

    def tally(self, seconds: float = 0.0) -> Tally:
        """This scan as a one-scan :class:`Tally` (``seconds``: time the segmenter took)."""
        return Tally(
            scans=1,
            expected=len(self.expected),
            extracted=len(self.counted),
            matched=len(self.matches),
            shared=len(self.matches) - len({m.line for m in self.matches}),
            ignored=len(self.ignored),
            short=len(self.short),
            angle_error_sum=sum(m.angle_error_deg for m in self.matches),
            offset_error_sum=sum(m.offset_error for m in self.matches),
            point_distance_sum=self.point_distance_sum,
            points=self.n_points,
            seconds=seconds,
        )


@dataclass(frozen=True)
class Tally:
    """Summed outcomes of many scans; ratios are of totals."""

    scans: int = 0
    expected: int = 0
    extracted: int = 0  # counted extracted lines
    matched: int = 0
    ignored: int = 0
    short: int = 0
    angle_error_sum: float = 0.0  # deg
    offset_error_sum: float = 0.0  # m
    point_distance_sum: float = 0.0  # m
    points: int = 0
    seconds: float = 0.0  # segmenter time
    shared: int = 0  # matches by a line already matched to another run of the same wall

    def __add__(self, other: Tally) -> Tally:
        if not isinstance(other, Tally):
            return NotImplemented
        return Tally(*(getattr(self, f.name) + getattr(other, f.name) for f in fields(self)))

    @property
    def true_pos(self) -> float:
        """matched / expected (NaN when nothing was expected)."""
        return ratio(self.matched, self.expected)

    @property
    def false_pos(self) -> float:
        """(extracted - matched lines) / extracted (0 when nothing was extracted); a line matched
        to several runs of one wall counts once (``shared``)."""
        if not self.extracted:
            return 0.0
        return (self.extracted - (self.matched - self.shared)) / self.extracted

    @property
    def angle_error_deg(self) -> float:
        """Mean angle error of the matches (deg)."""
        return ratio(self.angle_error_sum, self.matched)

    @property
    def offset_error(self) -> float:
        """Mean offset error of the matches (m)."""
        return ratio(self.offset_error_sum, self.matched)

    @property
    def paper_metric(self) -> float:
        """Mean orthogonal distance of measured points to their extracted line (m)."""
        return ratio(self.point_distance_sum, self.points)

    @property
    def ms_per_scan(self) -> float:
        return ratio(1000.0 * self.seconds, self.scans)

    def to_dict(self) -> dict[str, float | int | None]:
        """JSON-ready: the counts and the derived metrics (NaN as ``None``)."""
        return json_fields(
            self,
            ("scans", "expected", "extracted", "matched", "shared", "ignored", "short"),
            (
                "true_pos",
                "false_pos",
                "angle_error_deg",
                "offset_error",
                "paper_metric",
                "ms_per_scan",
            ),
        )


def aggregate(items: Iterable[tuple[Hashable, Tally]]) -> dict[Hashable, Tally]:
    """Sum tallies by key (e.g. ``(method, beams, spurious)`` or ``(method, scene)``)."""
    out: dict[Hashable, Tally] = {}
    for key, tally in items:
        out[key] = out.get(key, Tally()) + tally
    return out


# --- one scan -----------------------------------------------------------------------------


def evaluate_scan(
    lines: Sequence[LineLike],
    truths: Sequence[TruthLike],
    ranges: np.ndarray,
    angles: np.ndarray,
    *,
    rule: MatchRule = DEFAULT_RULE,
    angle_increment: float | None = None,
) -> ScanScore:
    """Score the ``lines`` extracted from one scan against its ``truths``.

    ``ranges`` ``(N,)`` m (NaN = no echo) and ``angles`` ``(N,)`` rad are the scan the lines came
    from (for the paper metric); ``angle_increment`` (rad) defaults to ``angles[1] - angles[0]``.
    """
    r = np.asarray(ranges, dtype=np.float64)
    a = np.asarray(angles, dtype=np.float64)
    if r.ndim != 1 or r.shape != a.shape:
        raise SegmenterError(f"ranges {r.shape} and angles {a.shape} must be equal (N,) arrays")
    if angle_increment is None:
        if a.shape[0] < 2:
            raise SegmenterError("need two beams or an angle_increment")
        angle_increment = float(a[1] - a[0])
    step = float(angle_increment)
    line_xy = _endpoints(lines)
    truth_xy = _endpoints(truths)
    lengths = np.hypot(*(line_xy[:, 1] - line_xy[:, 0]).T)
    is_long = lengths >= rule.min_extracted_length
    is_expected = np.array([rule.is_expected(t, step) for t in truths], dtype=bool)
    pairs = _pairs(line_xy, truth_xy, rule)

    eligible = pairs.ok & is_long[:, None] & is_expected[None, :]
    eligible &= pairs.overlap >= rule.min_overlap
    matches = _greedy(pairs, eligible)
    if rule.same_wall_runs:
        matches = matches + _same_wall_runs(matches, truths, eligible, pairs)
    matched = np.zeros(len(lines), dtype=bool)
    matched[[m.line for m in matches]] = True
    # unmatched long lines on minor pieces (together covering min_overlap of the line)
    candidates = np.flatnonzero(is_long & ~matched)
    on_minor = pairs.ok & ~is_expected[None, :]
    ignored = tuple(
        int(i)
        for i in candidates
        if _covered(pairs.line_lo[i, on_minor[i]], pairs.line_hi[i, on_minor[i]])
        >= rule.min_overlap * lengths[i]
    )
    ignored_set = set(ignored)
    dist_sum, n_points = point_distances(lines, r, a, rule)
    return ScanScore(
        matches=matches,
        expected=tuple(int(j) for j in np.flatnonzero(is_expected)),
        counted=tuple(int(i) for i in np.flatnonzero(is_long) if int(i) not in ignored_set),
        ignored=ignored,
        short=tuple(int(i) for i in np.flatnonzero(~is_long)),
        point_distance_sum=dist_sum,
        n_points=n_points,
    )


def match_lines(
    lines: Sequence[LineLike], truths: Sequence[TruthLike], rule: MatchRule = DEFAULT_RULE
) -> tuple[Match, ...]:
    """One-to-one matches between ``lines`` and ``truths`` (all taken as eligible, whatever their
    length), greedy by overlap fraction (ties: smaller angle error, then smaller indices)."""
    pairs = _pairs(_endpoints(lines), _endpoints(truths), rule)
    return _greedy(pairs, pairs.ok & (pairs.overlap >= rule.min_overlap))


@dataclass(frozen=True)
class _Pairs:
    """All (line i, truth j) pairs at once; arrays ``(n_lines, n_truths)``."""

    ok: np.ndarray  # bool: direction and endpoint tests pass
    overlap: np.ndarray  # fraction of the true segment covered
    angle: np.ndarray  # deg
    offset: np.ndarray  # m
    line_lo: np.ndarray  # m along the line: the overlap's interval on the extracted segment
    line_hi: np.ndarray


def _endpoints(items: Sequence[SegmentLike]) -> np.ndarray:
    """``(K, 2, 2)`` float64 start/end points."""
    if not items:
        return np.zeros((0, 2, 2))
    return np.array([(it.start, it.end) for it in items], dtype=np.float64).reshape(-1, 2, 2)


def _pairs(line_xy: np.ndarray, truth_xy: np.ndarray, rule: MatchRule) -> _Pairs:
    p, q = line_xy[:, None, 0, :], line_xy[:, None, 1, :]  # (n, 1, 2)
    s, e = truth_xy[None, :, 0, :], truth_xy[None, :, 1, :]  # (1, m, 2)
    len_t = np.hypot(*np.moveaxis(e - s, -1, 0))  # (1, m)
    len_l = np.hypot(*np.moveaxis(q - p, -1, 0))  # (n, 1)
    with np.errstate(invalid="ignore", divide="ignore"):
        u = (e - s) / len_t[..., None]  # (1, m, 2) true direction
        v = (q - p) / len_l[..., None]  # (n, 1, 2) extracted direction
        cos = np.abs(np.sum(u * v, axis=-1))
        sin = np.abs(u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0])
        angle = np.degrees(np.arctan2(sin, cos))  # (n, m), in [0, 90]
        nrm = np.stack([-u[..., 1], u[..., 0]], axis=-1)
        dp = np.sum((p - s) * nrm, axis=-1)
        dq = np.sum((q - s) * nrm, axis=-1)
        tp = np.sum((p - s) * u, axis=-1)
        tq = np.sum((q - s) * u, axis=-1)
        lo = np.maximum(0.0, np.minimum(tp, tq))
        hi = np.minimum(len_t, np.maximum(tp, tq))
        ov = np.maximum(0.0, hi - lo)
        overlap = ov / len_t
        # the same overlap as an interval along the extracted segment (for minor pieces)
        a = np.sum((s - p) * v, axis=-1)
        b = np.sum((e - p) * v, axis=-1)
        line_lo = np.maximum(0.0, np.minimum(a, b))
        line_hi = np.maximum(line_lo, np.minimum(len_l, np.maximum(a, b)))
    ok = (
        (len_t > 0)
        & (len_l > 0)
        & (angle <= rule.angle_tol_deg)
        & (np.abs(dp) <= rule.dist_tol)
        & (np.abs(dq) <= rule.dist_tol)
    )
    return _Pairs(
        ok=ok,
        overlap=np.where(ok, overlap, 0.0),
        angle=angle,
        offset=np.abs(0.5 * (dp + dq)),
        line_lo=line_lo,
        line_hi=line_hi,
    )


def _greedy(pairs: _Pairs, eligible: np.ndarray) -> tuple[Match, ...]:
    ii, jj = np.nonzero(eligible)
    # keys rounded so that float noise (e.g. of a change of frame) does not reorder ties
    overlap = np.round(pairs.overlap[ii, jj], 9)
    angle = np.round(pairs.angle[ii, jj], 6)
    order = np.lexsort((jj, ii, angle, -overlap))
    used_l: set[int] = set()
    used_t: set[int] = set()
    out: list[Match] = []
    for k in order:
        i, j = int(ii[k]), int(jj[k])
        if i in used_l or j in used_t:
            continue
        used_l.add(i)
        used_t.add(j)
        out.append(
            Match(
                line=i,
                truth=j,
                overlap=float(pairs.overlap[i, j]),
                angle_error_deg=float(pairs.angle[i, j]),
                offset_error=float(pairs.offset[i, j]),
            )
        )
    return tuple(out)


def _same_wall_runs(
    matches: tuple[Match, ...], truths: Sequence[TruthLike], eligible: np.ndarray, pairs: _Pairs
) -> tuple[Match, ...]:
    """Matches of the unmatched true segments to lines already matched to a segment of the same
    wall (``truth.wall``; none for truths without it) that are eligible for them too."""
    walls = [getattr(t, "wall", None) for t in truths]
    found = {m.truth for m in matches}
    extra: list[Match] = []
    for m in matches:
        wall = walls[m.truth]
        if wall is None:
            continue
        for j in np.flatnonzero(eligible[m.line]).tolist():
            if j not in found and walls[j] == wall:
                found.add(j)
                extra.append(
                    Match(
                        line=m.line,
                        truth=j,
                        overlap=float(pairs.overlap[m.line, j]),
                        angle_error_deg=float(pairs.angle[m.line, j]),
                        offset_error=float(pairs.offset[m.line, j]),
                    )
                )
    return tuple(extra)


def _covered(lo: np.ndarray, hi: np.ndarray) -> float:
    """Length of the union of intervals ``[lo, hi]``."""
    covered, reach = 0.0, -math.inf
    for a, b in sorted(zip(lo.tolist(), hi.tolist(), strict=True)):
        a = max(a, reach)
        if b > a:
            covered += b - a
            reach = b
    return covered


def point_distances(
    lines: Sequence[LineLike],
    ranges: np.ndarray,
    angles: np.ndarray,
    rule: MatchRule = DEFAULT_RULE,
) -> tuple[float, int]:
    """Paper metric parts: the sum (m) and the count of the orthogonal distances of each line's
    measured points to that line's ``(rho, alpha)``.

    A line's points are its inliers: of the valid beams ``first_beam .. last_beam``, the
    ``n_inliers`` nearest to the line (a line without ``n_inliers``: all of them). Taking every
    beam of the span instead would let one spurious return inside a long wall (metres off)
    dominate the metric and reward segmenters that cut lines at every outlier.
    """
    r = np.asarray(ranges, dtype=np.float64)
    a = np.asarray(angles, dtype=np.float64)
    n = r.shape[0]
    total, count = 0.0, 0
    for ln in lines:
        i, j = int(ln.first_beam), int(ln.last_beam)
        if not (0 <= i <= j < n):
            raise SegmenterError(f"line beams {i}..{j} outside the scan's {n} beams")
        rr, aa = r[i : j + 1], a[i : j + 1]
        ok = np.isfinite(rr) & (rr >= rule.range_min) & (rr < rule.range_max)
        d = np.abs(rr[ok] * np.cos(aa[ok] - ln.alpha) - ln.rho)
        k = getattr(ln, "n_inliers", None)
        if k is not None and 0 < int(k) < d.shape[0]:
            d = np.partition(d, int(k) - 1)[: int(k)]
        total += float(d.sum())
        count += int(d.shape[0])
    return total, count


def _length(a: Sequence[float], b: Sequence[float]) -> float:
    return math.hypot(b[0] - a[0], b[1] - a[1])
