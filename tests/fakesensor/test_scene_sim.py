"""Synthetic scans follow the measurement model; ground truth matches the geometry."""

from __future__ import annotations

import math

import numpy as np
import pytest

from driver.errors import ConfigError
from fakesensor.scene import (
    SCENES,
    BeamGeometry,
    MeasurementModel,
    Pose,
    SceneBuilder,
    SceneSimulator,
    builtin_scene,
    cast_rays,
    scan_sequence,
)
from fakesensor.sources import ranges_to_mm

QUIET = MeasurementModel(mixed_pixels=False)


def _wall_scene(d: float, half: float = 30.0):
    """One wall across the x axis at x = d, 2 * half long."""
    return SceneBuilder("wall").wall(d, -half, d, half).build()


def _point_segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    e = b - a
    t = min(1.0, max(0.0, float((p - a) @ e / (e @ e))))
    return float(np.hypot(*(p - a - t * e)))


def test_lms100_geometry():
    for step, n in ((1.0, 271), (0.5, 541), (0.25, 1081)):
        g = BeamGeometry.lms100(step)
        assert g.n_beams == n
        assert g.angle_min == pytest.approx(math.radians(-135.0))
        assert g.angle_max == pytest.approx(math.radians(135.0))
        assert g.angles().shape == (n,)
    with pytest.raises(ConfigError):
        BeamGeometry.lms100(0.3)


@pytest.mark.parametrize("d", [1.0, 5.0, 15.0])
def test_wall_at_d_reads_d_plus_noise(d):
    sim = SceneSimulator(
        _wall_scene(d), BeamGeometry.lms100(0.25), QUIET, pose=Pose(0.0, 0.0, 0.0), seed=3
    )
    errs = []
    for i in range(10):
        s = sim.scan(i)
        hit = np.isfinite(s.ranges)
        # the true range of beam a on the wall x = d is d / cos(a)
        true = d / np.cos(s.angles[hit])
        np.testing.assert_allclose(s.true_ranges[hit], true, rtol=1e-12)
        errs.append(s.ranges[hit].astype(np.float64) - true)
        centre = int(np.argmin(np.abs(s.angles)))
        assert abs(float(s.ranges[centre]) - d) < 5 * 0.012
    e = np.concatenate(errs)
    assert e.shape[0] > 3000
    assert abs(e.mean()) < 4 * 0.012 / math.sqrt(e.shape[0])
    assert e.std() == pytest.approx(0.012, rel=0.05)


def test_nothing_within_range_max_reads_no_echo():
    def wall_at(d: float):
        sim = SceneSimulator(
            _wall_scene(d, half=5.0),
            BeamGeometry.lms100(0.5),
            QUIET,
            pose=Pose(0.0, 0.0, 0.0),
            seed=1,
        )
        return sim.scan(0)

    far = wall_at(20.5)
    assert np.all(np.isnan(far.ranges))
    assert far.truth == ()
    near = wall_at(19.5)
    hit = np.isfinite(near.ranges)
    # only beams whose true range is under 20 m see the wall (noise blurs the last 5 cm)
    assert np.all(hit[near.true_ranges < 20.0 - 0.06])
    assert not np.any(hit[near.true_ranges >= 20.0 + 0.06])
    # cos(a) >= 19.5 / 20: |a| <= 12.8 deg, 25 or 26 beams each side at 0.5 deg
    assert 49 <= hit.sum() <= 53


def test_empty_directions_read_no_echo_and_walls_behind_are_hidden():
    scene = SceneBuilder("two").wall(3, -1, 3, 1).wall(6, -1, 6, 1).build()
    s = SceneSimulator(scene, BeamGeometry.lms100(0.5), QUIET, pose=Pose(0, 0, 0)).scan(0)
    assert set(np.unique(s.wall_index[np.isfinite(s.ranges)])) == {0}
    assert np.isnan(s.ranges[np.abs(s.angles) > math.atan2(1, 3) + 0.01]).all()


def test_truth_of_a_room_matches_the_geometry():
    # a 6 x 4 m room, sensor off-centre facing +x; a 0.4 m pillar occludes the front wall
    b = SceneBuilder("room").polyline([(0, 0), (6, 0), (6, 4), (0, 4)], closed=True)
    b.box(4.0, 2.0, 0.4, 0.4)
    scene = b.build()
    pose = Pose(2.0, 1.7, math.radians(5.0))
    s = SceneSimulator(scene, BeamGeometry.lms100(0.5), QUIET, pose=pose, seed=2).scan(0)
    walls = scene.walls
    by_wall: dict[int, list] = {}
    for t in s.truth:
        by_wall.setdefault(t.wall, []).append(t)
        # endpoints are the exact hit points of the first/last beam, on the wall
        for beam, p in ((t.first_beam, t.start), (t.last_beam, t.end)):
            assert s.wall_index[beam] == t.wall
            r = s.true_ranges[beam]
            assert p == pytest.approx((r * math.cos(s.angles[beam]), r * math.sin(s.angles[beam])))
            w = pose.to_world(np.array(p))
            assert _point_segment_distance(w, walls[t.wall, 0], walls[t.wall, 1]) < 1e-9
        run = s.wall_index[t.first_beam : t.last_beam + 1]
        assert np.all(run == t.wall)
        assert t.n_beams == t.last_beam - t.first_beam + 1  # nothing else in this scan
    front = int(np.flatnonzero(np.all(np.isclose(walls[:, :, 0], 6.0), axis=1))[0])
    assert len(by_wall[front]) == 2  # split by the pillar
    pillar_faces = [
        k for k in range(scene.n_walls) if np.all(np.abs(walls[k] - (4.0, 2.0)) <= 0.2 + 1e-9)
    ]
    assert len(pillar_faces) == 4
    assert set(pillar_faces) & set(by_wall)  # the pillar's near face is seen
    # the two pieces of the front wall end where the pillar's silhouette begins
    a, b2 = sorted(by_wall[front], key=lambda t: t.first_beam)
    gap = s.wall_index[a.last_beam + 1 : b2.first_beam]
    assert np.all(np.isin(gap, pillar_faces))


def test_truth_excludes_outliers_and_counts_measured_beams():
    model = MeasurementModel(spurious_ratio=0.1, dropout_ratio=0.1, mixed_pixels=False)
    sim = SceneSimulator(
        _wall_scene(4.0), BeamGeometry.lms100(0.5), model, pose=Pose(0, 0, 0), seed=5
    )
    s = sim.scan(0)
    (t,) = s.truth
    measured = np.isfinite(s.ranges) & ~s.outlier & (s.wall_index == 0)
    assert t.n_beams == int(measured.sum())
    assert measured[t.first_beam] and measured[t.last_beam]
    assert t.first_beam == int(np.flatnonzero(measured)[0])


def test_determinism_by_seed_and_index():
    scene = builtin_scene("lab")
    model = MeasurementModel(spurious_ratio=0.05, dropout_ratio=0.01)
    a = SceneSimulator(scene, BeamGeometry.lms100(0.5), model, seed=7)
    b = SceneSimulator(scene, BeamGeometry.lms100(0.5), model, seed=7)
    c = SceneSimulator(scene, BeamGeometry.lms100(0.5), model, seed=8)
    s3 = a.scan(3)
    b.scan(0)
    t3 = b.scan(3)  # call order does not matter
    np.testing.assert_array_equal(s3.ranges, t3.ranges)
    assert s3.truth == t3.truth
    assert not np.array_equal(s3.ranges, c.scan(3).ranges, equal_nan=True)
    assert not np.array_equal(s3.ranges, a.scan(4).ranges, equal_nan=True)
    seq = [x.ranges for x in scan_sequence(scene, BeamGeometry.lms100(0.5), model, seed=7, count=4)]
    np.testing.assert_array_equal(seq[3], s3.ranges)


@pytest.mark.parametrize("ratio", [0.02, 0.1])
def test_spurious_ratio_is_respected(ratio):
    model = MeasurementModel(spurious_ratio=ratio, mixed_pixels=False)
    sim = SceneSimulator(builtin_scene("office"), BeamGeometry.lms100(0.25), model, seed=11)
    n = hits = 0
    for i in range(0, 400, 20):
        s = sim.scan(i)
        n += s.n_beams
        hits += int(s.outlier.sum())
        spur = s.outlier & np.isfinite(s.true_ranges)
        # spurious returns are short: in front of the true surface
        assert np.all(s.ranges[spur] <= s.true_ranges[spur] + 0.001)
    p = hits / n
    assert abs(p - ratio) < 4 * math.sqrt(ratio * (1 - ratio) / n)


def test_dropout_ratio_is_respected():
    model = MeasurementModel(dropout_ratio=0.05, mixed_pixels=False)
    sim = SceneSimulator(
        _wall_scene(3.0), BeamGeometry.lms100(0.25), model, pose=Pose(0, 0, 0), seed=2
    )
    lost = valid = 0
    for i in range(20):
        s = sim.scan(i)
        vis = s.true_ranges < 20.0
        valid += int(vis.sum())
        lost += int(np.isnan(s.ranges[vis]).sum())
    p = lost / valid
    assert abs(p - 0.05) < 4 * math.sqrt(0.05 * 0.95 / valid)


def test_mixed_pixels_read_between_foreground_and_background():
    # a panel 2 m away in front of a wall 6 m away: two depth edges
    scene = SceneBuilder("edge").wall(6, -10, 6, 10).wall(2, -0.5, 2, 0.5).build()
    model = MeasurementModel(mixed_pixel_ratio=1.0, sigma=0.0)
    s = SceneSimulator(scene, BeamGeometry.lms100(0.5), model, pose=Pose(0, 0, 0)).scan(0)
    mixed = np.flatnonzero(s.outlier)
    assert mixed.shape[0] == 2
    for k in mixed:
        assert 2.0 < s.ranges[k] < 6.0 / math.cos(s.angles[k])
        # at an edge: a neighbour sees the other surface
        assert s.wall_index[k - 1] != s.wall_index[k + 1]
    off = SceneSimulator(
        scene, BeamGeometry.lms100(0.5), MeasurementModel(mixed_pixels=False), pose=Pose(0, 0, 0)
    ).scan(0)
    assert not off.outlier.any()


def test_cast_rays_matches_a_scalar_reference():
    rng = np.random.default_rng(0)
    walls = rng.uniform(-5, 5, size=(30, 2, 2))
    ang = rng.uniform(-math.pi, math.pi, size=200)
    dirs = np.stack([np.cos(ang), np.sin(ang)], axis=1)
    o = np.array([0.3, -0.2])
    t, idx = cast_rays(o, dirs, walls)
    for i, d in enumerate(dirs):
        best, best_k = math.inf, -1
        for k, (p, q) in enumerate(walls):
            m = np.array([d, p - q]).T
            if abs(np.linalg.det(m)) < 1e-12:
                continue
            tt, uu = np.linalg.solve(m, p - o)
            if tt > 0 and 0 <= uu <= 1 and tt < best:
                best, best_k = tt, k
        assert idx[i] == best_k
        if best_k >= 0:
            assert t[i] == pytest.approx(best)
        else:
            assert math.isinf(t[i])


def test_cast_rays_in_blocks_gives_the_same_hits(monkeypatch):
    from fakesensor.scene import raycast

    rng = np.random.default_rng(1)
    walls = rng.uniform(-8, 8, size=(300, 2, 2))
    ang = np.linspace(-math.pi, math.pi, 721)
    dirs = np.stack([np.cos(ang), np.sin(ang)], axis=1)
    whole = cast_rays(np.zeros(2), dirs, walls)
    monkeypatch.setattr(raycast, "BLOCK_ELEMENTS", 721 * 7)  # blocks of 7 walls
    blocks = raycast.cast_rays(np.zeros(2), dirs, walls)
    np.testing.assert_array_equal(whole[1], blocks[1])
    np.testing.assert_array_equal(whole[0], blocks[0])


@pytest.mark.parametrize("name", SCENES)
def test_builtin_scenes_are_sensible(name):
    scene = builtin_scene(name)
    assert scene.name == name and scene.n_walls > 20 and len(scene.poses) >= 8
    # poses stand in free space
    for p in scene.poses:
        d = min(_point_segment_distance(p.position, w[0], w[1]) for w in scene.walls)
        assert d > 0.2, (p, d)
    sim = SceneSimulator(scene, BeamGeometry.lms100(1.0), QUIET, path=scene.poses)
    echo, beyond = [], 0
    for i in range(len(scene.poses)):
        s = sim.scan(i)
        echo.append(np.isfinite(s.ranges).mean())
        beyond += int(np.sum(np.isfinite(s.true_ranges) & (s.true_ranges >= 20.0)))
        assert len(s.truth) >= 3
    assert np.mean(echo) > 0.85  # mostly within 20 m
    x0, y0, x1, y1 = scene.bounds()
    assert math.hypot(x1 - x0, y1 - y0) > 20.0  # and some walls beyond
    if name != "lab":
        assert beyond > 0


@pytest.mark.parametrize("name", SCENES)
def test_builtin_walks_stay_in_free_space(name):
    scene = builtin_scene(name)
    path = scene.path(spacing=0.05)
    assert len(path) > 100
    pts = np.array([[p.x, p.y] for p in path])  # (P, 2)
    a, e = scene.walls[:, 0], scene.walls[:, 1] - scene.walls[:, 0]  # (M, 2)
    q = pts[:, None, :] - a[None]  # (P, M, 2)
    t = np.clip(np.einsum("pmk,mk->pm", q, e) / np.einsum("mk,mk->m", e, e), 0.0, 1.0)
    d = np.hypot(*np.moveaxis(q - t[..., None] * e[None], -1, 0))
    assert d.min() > 0.15
    # bouncing: the walk ends next to where it starts, and steps are small
    steps = np.hypot(*np.diff(np.vstack([pts, pts[:1]]), axis=0).T)
    assert steps.max() <= 0.05 + 1e-9


def test_ranges_mm_and_points():
    s = SceneSimulator(
        _wall_scene(2.0, half=1.0), BeamGeometry.lms100(1.0), QUIET, pose=Pose(0, 0, 0)
    ).scan(0)
    mm = ranges_to_mm(s.ranges)  # what the device sends of it
    assert mm.dtype == np.uint16
    assert np.all(mm[np.isnan(s.ranges)] == 0)
    hit = np.isfinite(s.ranges)
    np.testing.assert_array_equal(mm[hit], np.rint(s.ranges[hit] * 1000).astype(np.uint16))
    pts = s.points()
    np.testing.assert_allclose(pts[hit, 0], 2.0, atol=0.06)


def test_bad_arguments_are_typed_errors():
    scene = builtin_scene("office")
    with pytest.raises(ConfigError):
        MeasurementModel(spurious_ratio=1.5)
    with pytest.raises(ConfigError):
        MeasurementModel(sigma=-1.0)
    with pytest.raises(ConfigError):
        SceneSimulator(scene, seed=-1)
    with pytest.raises(ConfigError):
        SceneSimulator(scene, path=())
    with pytest.raises(ConfigError):
        SceneSimulator(scene).scan(-1)
    with pytest.raises(ConfigError):
        builtin_scene("garage")


@pytest.mark.parametrize("name", SCENES)
def test_truth_lies_on_the_walls_of_every_builtin_scene(name):
    scene = builtin_scene(name)
    model = MeasurementModel(spurious_ratio=0.05, dropout_ratio=0.01)
    sim = SceneSimulator(scene, BeamGeometry.lms100(0.5), model, seed=9)
    n_path = len(sim.path)
    for index in range(0, n_path, n_path // 6):
        s = sim.scan(index)
        assert s.truth
        for t in s.truth:
            a, b = scene.walls[t.wall]
            for p in (t.start, t.end):
                w = s.pose.to_world(np.array(p))
                assert _point_segment_distance(w, a, b) < 1e-9
            run = slice(t.first_beam, t.last_beam + 1)
            assert np.all(s.wall_index[run] == t.wall)
            assert np.all(s.true_ranges[run] < 20.0)
            ok = np.isfinite(s.ranges[run]) & ~s.outlier[run]
            assert t.n_beams == int(ok.sum()) >= 2
        # runs do not overlap and come in beam order
        firsts = [t.first_beam for t in s.truth]
        lasts = [t.last_beam for t in s.truth]
        assert firsts == sorted(firsts)
        assert all(l0 < f1 for l0, f1 in zip(lasts, firsts[1:], strict=False))
