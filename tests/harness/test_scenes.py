"""Randomised scenes: every kind draws a valid scene, and its ground truth is what a localizer
wants (one segment per visible wall stretch, none across a doorway, none on a round pillar)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from driver.errors import ConfigError
from fakesensor.scene import BeamGeometry, MeasurementModel, Pose, SceneBuilder, SceneSimulator
from fakesensor.scene.clutter import _distance_to_walls
from harness.evaluation import DEFAULT_RULE
from harness.scenes import KINDS, Variation, generate_scene

GEOMETRY = BeamGeometry.lms100(0.5)


def _draw(kind: str, seed: int, n_poses: int = 3):
    return generate_scene(kind, np.random.default_rng([seed, KINDS.index(kind)]), n_poses=n_poses)


@pytest.mark.parametrize("kind", KINDS)
def test_every_kind_draws_a_scene_with_free_poses_and_its_own_noise(kind):
    g = _draw(kind, 0)
    assert g.scene.kind == kind and len(g.scene.poses) == 3
    for p in g.scene.poses:  # clear of walls, furniture and clutter
        assert _distance_to_walls(g.scene.walls, p.x, p.y) >= 0.5
    assert 0.008 <= g.model.sigma <= 0.020 and g.model.spurious_ratio == 0.0
    again = _draw(kind, 0)
    np.testing.assert_array_equal(again.scene.walls, g.scene.walls)
    assert again.scene.poses == g.scene.poses and again.model == g.model
    other = _draw(kind, 1)
    assert other.scene.walls.shape != g.scene.walls.shape or not np.array_equal(
        other.scene.walls, g.scene.walls
    )
    scan = g.simulator(GEOMETRY, spurious=0.02, seed=5).scan(0)
    assert any(DEFAULT_RULE.is_expected(t, GEOMETRY.angle_increment) for t in scan.truth)


def test_what_varies_from_scene_to_scene():
    scenes = [_draw("office", s, n_poses=1) for s in range(30)]
    sigmas = [g.model.sigma for g in scenes]
    assert min(sigmas) < 0.011 and max(sigmas) > 0.017
    widths = [g.scene.bounds()[2] - g.scene.bounds()[0] for g in scenes]
    assert max(widths) - min(widths) > 3.0
    assert len({g.clutter_objects for g in scenes}) > 3
    assert any(g.dark.shape[0] == 0 for g in scenes) and any(g.dark.shape[0] >= 2 for g in scenes)
    ratios = [g.model.mixed_pixel_ratio for g in scenes]
    assert min(ratios) >= 0.2 and max(ratios) <= 0.8 and max(ratios) - min(ratios) > 0.3


def test_bad_kind_and_bad_variation_are_typed_errors():
    with pytest.raises(ConfigError):
        generate_scene("garage", np.random.default_rng(0))
    with pytest.raises(ConfigError):
        generate_scene("office", np.random.default_rng(0), n_poses=0)
    with pytest.raises(ConfigError):
        Variation(sigma=(0.02, 0.01))


def _collinear(t_world: np.ndarray, seg: np.ndarray, tol: float = 1e-6) -> bool:
    """Whether both ends of ``t_world`` (2, 2) lie on the infinite line of ``seg`` (2, 2)."""
    u = (seg[1] - seg[0]) / np.linalg.norm(seg[1] - seg[0])
    n = np.array([-u[1], u[0]])
    return bool(np.all(np.abs((t_world - seg[0]) @ n) < tol))


def _along(points: np.ndarray, seg: np.ndarray) -> np.ndarray:
    u = (seg[1] - seg[0]) / np.linalg.norm(seg[1] - seg[0])
    return (points - seg[0]) @ u


def test_a_doorway_splits_its_wall_into_two_truth_segments():
    """Seen from the room facing the doorway, the door wall gives one truth segment on each side
    of the gap, and none spans the gap."""
    checked = 0
    for seed in range(6):
        g = _draw("doorway", seed, n_poses=1)
        assert g.openings.shape[0] >= 2
        for gap in g.openings:
            mid = gap.mean(axis=0)
            # a pose 2 m into the room from the doorway, facing it
            u = (gap[1] - gap[0]) / np.linalg.norm(gap[1] - gap[0])
            inward = np.array([-u[1], u[0]])  # rooms are drawn counter-clockwise
            p = mid + 2.0 * inward
            sim = SceneSimulator(
                g.scene,
                GEOMETRY,
                g.model,
                pose=Pose(float(p[0]), float(p[1]), math.atan2(-inward[1], -inward[0])),
                dark=g.dark,
            )
            scan = sim.scan(0)
            on_wall = []
            for t in scan.truth:
                w = scan.pose.to_world(np.array([t.start, t.end]))
                if _collinear(w, gap):
                    on_wall.append(np.sort(_along(w, gap)))
            lo, hi = 0.0, float(np.linalg.norm(gap[1] - gap[0]))
            for a, b in on_wall:  # none reaches into the gap
                assert b <= lo + 1e-6 or a >= hi - 1e-6
            if len(on_wall) >= 2:
                assert any(b <= lo + 1e-6 for _a, b in on_wall)
                assert any(a >= hi - 1e-6 for a, _b in on_wall)
                checked += 1
    assert checked >= 6


def test_round_pillars_give_no_expected_truth():
    found = 0
    for seed in range(4):
        g = _draw("pillars", seed)
        assert g.pillars.shape[0] >= 2
        sim = g.simulator(GEOMETRY, seed=1)
        for i in range(len(g.scene.poses)):
            scan = sim.scan(i)
            for t in scan.truth:
                w = scan.pose.to_world(np.array([t.start, t.end]))
                d = np.hypot(*(w[:, None, :] - g.pillars[None, :, :2]).transpose(2, 0, 1))
                if np.any(np.all(d <= g.pillars[None, :, 2] + 1e-6, axis=0)):
                    found += 1
                    assert not DEFAULT_RULE.is_expected(t, GEOMETRY.angle_increment)
    assert found > 0  # pillars were seen (their facets are truth, too short to be expected)


def test_the_long_corridor_is_30_m_and_seen_along_its_length():
    g = _draw("long_corridor", 0)
    x0, _y0, x1, _y1 = g.scene.bounds()
    assert x1 - x0 == pytest.approx(30.0)
    for p in g.scene.poses:
        assert p.x <= 5.0 and abs(p.theta) <= math.radians(25.0)


def test_a_cabinet_against_a_wall_cuts_the_wall_into_the_stretches_beside_it():
    g = _draw("furniture", 2, n_poses=4)
    sim = g.simulator(GEOMETRY, seed=0)
    split = 0
    for i in range(4):
        scan = sim.scan(i)
        walls = [t.wall for t in scan.truth]
        split += sum(walls.count(w) > 1 for w in set(walls))
    assert split > 0


def test_a_dark_stretch_reads_no_echo_and_splits_the_wall_as_an_opening_would():
    scene = SceneBuilder("wall").wall(3.0, -10.0, 3.0, 10.0).build()
    dark = np.array([[[3.0, -0.5], [3.0, 0.5]]])
    sim = SceneSimulator(scene, GEOMETRY, pose=Pose(0.0, 0.0, 0.0), dark=dark)
    scan = sim.scan(0)
    y = scan.true_ranges * np.sin(scan.angles)
    on_dark = (scan.wall_index == 0) & (np.abs(y) < 0.5 - 1e-3)
    assert on_dark.sum() > 10 and np.all(np.isnan(scan.ranges[on_dark]))
    assert np.isfinite(scan.ranges[(scan.wall_index == 0) & (np.abs(y) > 0.6)]).mean() > 0.9
    # one truth on each side of the dark stretch, as for a doorway onto a space beyond 20 m
    assert len(scan.truth) == 2
    (lo, hi) = sorted(scan.truth, key=lambda t: t.start[1])
    assert max(lo.start[1], lo.end[1]) <= -0.5 + 0.02 and min(hi.start[1], hi.end[1]) >= 0.5 - 0.02
    # single dropped-out beams do not split a wall
    sim = SceneSimulator(
        scene, GEOMETRY, MeasurementModel(dropout_ratio=0.1), pose=Pose(0.0, 0.0, 0.0)
    )
    assert len(sim.scan(0).truth) == 1
    with pytest.raises(ConfigError):
        SceneSimulator(scene, GEOMETRY, pose=Pose(0.0, 0.0, 0.0), dark=np.zeros((2, 2)))
