"""Lines per scan and scan-to-scan persistence (real captures, no ground truth)."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest

from fakesensor.scene import BeamGeometry, MeasurementModel, Pose, SceneSimulator, builtin_scene
from harness.real_eval import (
    RealResult,
    UnstablePlace,
    evaluate_sequence,
    format_real,
    in_frame,
    is_static,
    persisted_lines,
    share_in_view,
    unstable_places,
)
from segmenter import make_segmenter
from service.cli.main import main
from service.cli.segment import capture_scans
from tests.harness.test_evaluation import line  # a real Line through two points

TIM781S = (
    Path(__file__).resolve().parent.parent
    / "data"
    / "sick_scan_xd__20210125-tim781s-scandata.pcapng.json"
)
LMS511 = (
    Path(__file__).resolve().parent.parent / "data" / "sick_scan_xd__20210302_lms511.pcapng.json"
)


def test_a_line_persists_within_3_deg_6_cm_and_half_its_length():
    a = [line((1.0, -1.0), (1.0, 1.0))]
    assert persisted_lines(a, [line((1.05, -1.0), (1.05, 1.0))]) == 1  # 5 cm off
    assert persisted_lines(a, [line((1.07, -1.0), (1.07, 1.0))]) == 0  # 7 cm off
    assert persisted_lines(a, [line((1.0, 0.0), (1.0, 1.1))]) == 1  # covers half of it
    assert persisted_lines(a, [line((1.0, 0.2), (1.0, 1.1))]) == 0  # covers 40 %
    t = math.radians(4.0)  # turned 4 deg about its midpoint
    turned = line((1.0 - math.sin(t), -math.cos(t)), (1.0 + math.sin(t), math.cos(t)))
    assert persisted_lines(a, [turned]) == 0
    assert persisted_lines(a, []) == 0 and persisted_lines([], a) == 0
    # one to one: one line of the next scan carries one line of this scan
    two = [line((1.0, -1.0), (1.0, 1.0)), line((1.01, -1.0), (1.01, 1.0))]
    assert persisted_lines(two, a) == 1


def test_static_pairs_are_told_from_a_moving_sensor():
    sim = SceneSimulator(
        builtin_scene("office"), BeamGeometry.lms100(0.5), MeasurementModel(), seed=1
    )
    p = sim.pose_at(0)
    s0, s1 = sim.scan_at(p, 0), sim.scan_at(p, 1)
    assert is_static(s0.ranges, s1.ranges)  # the same pose, new noise
    moved = sim.scan_at(Pose(p.x + 0.3, p.y, p.theta + 0.05), 2)
    assert not is_static(s0.ranges, moved.ranges)
    assert not is_static(s0.ranges, s0.ranges[:-1])
    assert not is_static(np.full(5, np.nan), np.full(5, np.nan))


def test_persistence_over_a_synthetic_sequence():
    """Nine scans from one pose, then three from a moving sensor; the segmenter returns the
    walls of the first scan, without the first of them on every third call."""
    sim = SceneSimulator(
        builtin_scene("office"), BeamGeometry.lms100(0.5), MeasurementModel(), seed=2
    )
    p = sim.pose_at(0)
    scans = [sim.scan_at(p, i) for i in range(9)]
    scans += [sim.scan_at(Pose(p.x + 0.5 * k, p.y, p.theta), 9 + k) for k in range(1, 4)]
    walls = [line(t.start, t.end, t.first_beam, t.last_beam) for t in scans[0].truth]
    k_all = len(walls)
    calls = []

    def segment(ranges, angles):
        calls.append(1)
        return walls[1:] if len(calls) % 3 == 0 else walls

    res = evaluate_sequence(((s.ranges, s.angles) for s in scans), segment, file="x", method="m")
    counts = [k_all - 1 if (i + 1) % 3 == 0 else k_all for i in range(12)]
    assert res.scans == 12 and res.pairs == 11 and res.lines == sum(counts)
    assert res.static_pairs == 8  # the pairs within the first 9 scans; moving ones left out
    assert res.compared == sum(counts[:8])
    lost = sum(1 for i in range(8) if counts[i + 1] < counts[i])  # the next scan lacks one
    assert lost == 3 and res.persisted == res.compared - lost
    assert res.persistence == pytest.approx(1 - lost / res.compared)
    assert res.lines_per_scan == pytest.approx(sum(counts) / 12)
    assert res.to_dict()["persistence"] == pytest.approx(res.persistence)
    # the place where lines came and went: the first wall, lost after scans 1, 4 and 7, of the
    # six compared scans that had it
    (place,) = res.unstable
    mid = (np.asarray(walls[0].start) + np.asarray(walls[0].end)) / 2
    assert (place.x, place.y) == pytest.approx(tuple(mid))
    assert place.lost == 3 and place.first_scan == 1
    assert (
        place.seen
        == 6
        + sum(  # with the other walls' lines whose midpoints lie that near
            6 * (math.dist(mid, (np.asarray(w.start) + np.asarray(w.end)) / 2) <= 0.3)
            for w in walls[1:]
        )
    )
    assert place.length == pytest.approx(walls[0].length)
    assert place.range == pytest.approx(math.hypot(*mid))
    assert res.to_dict()["unstable"] == [dataclasses.asdict(place)]
    text = format_real([res])
    assert "where lines come and go (m, x):" in text and "3 of " in text and "scan 1)" in text
    # no poses: nothing in motion, and the table has no column for it
    assert res.moving_pairs == res.moving_compared == 0 and "in motion" not in text
    assert res.to_dict()["persistence_moving"] is None


def test_points_move_between_the_frames_of_two_poses():
    pts = np.array([[1.0, 0.0], [0.0, 2.0]])
    # a sensor 1 m further along x and turned 90 deg left sees (1, 0) at (0, 0), (0, 2) at (2, 1)
    moved = in_frame(pts, (0.0, 0.0, 0.0), (1.0, 0.0, math.pi / 2))
    np.testing.assert_allclose(moved, [[0.0, 0.0], [2.0, 1.0]], atol=1e-12)
    a, b = (0.3, -1.2, 0.7), (2.0, 0.5, -2.9)
    np.testing.assert_allclose(in_frame(in_frame(pts, a, b), b, a), pts, atol=1e-12)


def test_a_line_is_in_view_unless_outside_the_field_of_view_or_hidden():
    angles = np.radians(np.arange(-90.0, 90.5, 0.5))  # 361 beams, -90 to 90 deg
    ranges = np.full(angles.shape, np.nan)
    front = np.abs(angles) < 1.2
    ranges[front] = 2.0 / np.cos(angles[front])  # a wall at x = 2 m
    wall = np.array([[[2.0, -1.0], [2.0, 1.0]]])
    assert share_in_view(wall, ranges, angles) == pytest.approx([1.0])
    behind = np.array([[[-2.0, -1.0], [-2.0, 1.0]]])  # outside the field of view
    farther = np.array([[[3.0, -1.0], [3.0, 1.0]]])  # hidden behind the wall at x = 2
    nearer = np.array([[[1.0, -0.5], [1.0, 0.5]]])  # the beams pass it: in view (and not there)
    dark = np.array([[[0.3, 1.5], [0.2, 1.8]]])  # beams without echo hide nothing
    assert share_in_view(np.concatenate([behind, farther, nearer, dark]), ranges, angles) == (
        pytest.approx([0.0, 0.0, 1.0, 1.0])
    )
    hidden = ranges.copy()
    hidden[angles > 0] = 1.0  # something nearer on the left half
    assert share_in_view(wall, hidden, angles)[0] == pytest.approx(6 / 11)  # 5 of 11 hidden
    # the same scan mounted upside down (descending angles) sees the same
    assert share_in_view(wall, hidden[::-1], angles[::-1])[0] == pytest.approx(6 / 11)
    assert share_in_view(wall[:0], ranges, angles).shape == (0,)


def _moving_office(steps: int) -> tuple[list, list]:
    """An office seen from a sensor moving 5 cm and turning 0.6 deg per scan: scans, poses."""
    sim = SceneSimulator(
        builtin_scene("office"), BeamGeometry.lms100(0.5), MeasurementModel(), seed=3
    )
    p = sim.pose_at(0)
    poses = [
        Pose(
            p.x + 0.05 * k * math.cos(p.theta),
            p.y + 0.05 * k * math.sin(p.theta),
            p.theta + 0.01 * k,
        )
        for k in range(steps)
    ]
    return [sim.scan_at(q, k) for k, q in enumerate(poses)], poses


def test_persistence_in_motion_moves_the_lines_by_the_logged_poses():
    scans, poses = _moving_office(20)
    walls = {  # each scan's true walls, those of 10 beams or more
        id(s.ranges): [line(t.start, t.end) for t in s.truth if t.n_beams >= 10] for s in scans
    }

    def truth(ranges, angles):  # a segmenter that returns them
        return walls[id(ranges)]

    def run(logged):
        items = (
            (s.ranges, s.angles, (q.x, q.y, q.theta)) for s, q in zip(scans, logged, strict=True)
        )
        return evaluate_sequence(items, truth, file="office", method="truth")

    res = run(poses)
    assert res.static_pairs == 0 and res.moving_pairs == 19 and res.compared == 0
    assert res.moving_compared > 10 * 19  # most walls stay in view from scan to scan
    assert res.persistence_moving > 0.95 and res.to_dict()["persistence_moving"] > 0.95
    text = format_real([res])
    assert "in motion" in text and f"{res.persistence_moving:.3f}" in text
    # poses off by 0.3 m sideways in every other scan: the moved walls no longer line up
    off = [Pose(q.x, q.y + 0.3 * (k % 2), q.theta) for k, q in enumerate(poses)]
    assert run(off).persistence_moving < 0.5
    # the real segmenter on the same scans
    hybrid = evaluate_sequence(
        ((s.ranges, s.angles, (q.x, q.y, q.theta)) for s, q in zip(scans, poses, strict=True)),
        make_segmenter("hybrid"),
    )
    assert hybrid.moving_compared > 0 and hybrid.persistence_moving > 0.9


def test_lost_lines_are_grouped_by_place_most_lost_first():
    mids = np.array([[1.0, 0.0], [1.0, 0.25], [3.0, 0.0], [3.1, 0.0], [3.0, 0.2], [1.0, 0.0]])
    lengths = np.array([0.5, 0.7, 1.0, 2.0, 3.0, 0.9])
    scans = np.array([0, 1, 2, 3, 4, 5])
    kept = np.array([False, False, False, False, False, True])
    far, near = unstable_places(mids, lengths, scans, kept)
    # three lost near (3, 0), two near (1, 0) (0.25 m apart: one place) plus one kept there
    r = math.hypot(3.0, 0.2)  # the median of the three distances
    assert far == UnstablePlace(3.0, 0.0, lost=3, seen=3, length=2.0, range=r, first_scan=2)
    assert (near.x, near.y, near.lost, near.seen, near.first_scan) == (1.0, 0.0, 2, 3, 0)
    assert near.length == pytest.approx(0.6)
    assert near.range == pytest.approx((1.0 + math.hypot(1.0, 0.25)) / 2)
    # a line farther than the radius from a place's first lost line starts a place of its own
    assert len(unstable_places(mids, lengths, scans, kept, radius=0.2)) == 3
    assert len(unstable_places(mids, lengths, scans, kept, most=1)) == 1
    assert unstable_places(mids[:0], lengths[:0], scans[:0], kept[:0]) == ()


@pytest.mark.skipif(not LMS511.exists(), reason="the LMS511 capture is not here")
def test_eval_real_on_the_lms511_capture(capsys):
    argv = ["eval", "--set", "none", "--method", "hybrid", "--real", str(LMS511), "--json"]
    assert main(argv) == 0
    (row,) = json.loads(capsys.readouterr().out)["real"]
    assert row["file"] == str(LMS511) and row["method"] == "hybrid"
    assert row["scans"] == 174 and row["pairs"] == 173 and row["static_pairs"] == 173
    assert row["lines_per_scan"] > 1 and 0.5 < row["persistence"] <= 1.0
    table = format_real([RealResult(**{k: row[k] for k in _COUNTS})])
    assert "lines/scan" in table and "173/173" in table
    assert f"{row['persistence']:.3f}" in table and str(LMS511) in table
    assert main(["eval", "--set", "none"]) == 2  # nothing to measure


@pytest.mark.skipif(not TIM781S.exists(), reason="the TiM781S capture is not here")
def test_eval_real_segments_with_the_base_seed_of_scanseg_segment(capsys):
    # the same scan gives the same lines in eval --real and in segment at the same --seed (the
    # base seed itself, not a draw from a generator seeded by it: they differ by 2 lines here)
    argv = ["eval", "--set", "none", "--method", "hybrid", "--real", str(TIM781S), "--json"]
    assert main([*argv, "--seed", "3"]) == 0
    (row,) = json.loads(capsys.readouterr().out)["real"]
    segment = make_segmenter("hybrid", seed=3)
    assert row["lines"] == sum(len(segment(r, a)) for r, a, _ in capture_scans(str(TIM781S)))
    # where lines came and went: every lost line in one of the few places listed
    lost = row["compared"] - row["persisted"]
    assert 0 < len(row["unstable"]) <= 5 and sum(p["lost"] for p in row["unstable"]) == lost
    assert all(p["lost"] <= p["seen"] and p["length"] > 0 for p in row["unstable"])


_COUNTS = ("file", "method", "scans", "lines", "pairs", "static_pairs", "compared", "persisted")
