"""map_server occupancy grids (.yaml + .pgm) as scenes, the sweep ray caster, walked paths."""

from __future__ import annotations

import itertools
import math
from pathlib import Path

import numpy as np
import pytest

from driver.errors import ConfigError
from fakesensor.scene import BeamGeometry, Pose, SceneSimulator, builtin_scene, resolve_scene
from fakesensor.scene.occupancy import (
    grid_walls,
    load_occupancy_scene,
    parse_map_yaml,
    read_map_yaml,
    read_pgm,
)
from fakesensor.scene.path import load_waypoints, walk
from fakesensor.scene.raycast import cast_rays
from fakesensor.scene.sweep import cast_beams
from tests.fakesensor.conftest import RawClient

FREE, UNKNOWN, WALL = 254, 205, 0  # the grey values map_saver writes


def building_grid(resolution: float = 0.05) -> np.ndarray:
    """A 40 m x 25 m floor, row 0 at the top: outer walls, a corridor (y 10..12 m) with rooms on
    both sides and doors, a slanted wall, round pillars, unknown space beyond the east wall."""
    rows, cols = round(25 / resolution), round(40 / resolution)
    g = np.full((rows, cols), FREE, dtype=np.uint8)

    def box(x0: float, y0: float, x1: float, y1: float, value: int = WALL) -> None:
        """Fill the cells of world x0..x1, y0..y1 (m from the lower-left corner)."""
        c0, c1 = round(x0 / resolution), round(x1 / resolution)
        r0, r1 = rows - round(y1 / resolution), rows - round(y0 / resolution)
        g[r0:r1, c0:c1] = value

    box(36.0, 0.0, 40.0, 25.0, UNKNOWN)
    t = 0.15
    for x0, y0, x1, y1 in ((0, 0, 36, t), (0, 25 - t, 36, 25), (0, 0, t, 25), (36 - t, 0, 36, 25)):
        box(x0, y0, x1, y1)
    box(0, 10 - t, 36, 10)  # corridor walls
    box(0, 12, 36, 12 + t)
    for x in (6.0, 12.0, 18.0, 24.0, 30.0):  # room walls
        box(x, 0, x + t, 10)
        box(x, 12, x + t, 25)
    for x in (1.0, 7.0, 13.0, 19.0, 25.0, 31.0):  # doors, 0.9 m
        box(x + 1.0, 10 - t, x + 1.9, 10, FREE)
        box(x + 1.0, 12, x + 1.9, 12 + t, FREE)
    for k in range(200):  # a slanted wall in the first room
        x, y = 1.0 + 4.0 * k / 200, 14.0 + 8.0 * k / 200
        box(x, y, x + t, y + t)
    for cx, cy in ((9.0, 5.0), (15.0, 20.0), (27.0, 5.0)):  # pillars, r = 0.3 m
        rr, cc = np.mgrid[0:rows, 0:cols]
        yy, xx = (rows - 1 - rr + 0.5) * resolution, (cc + 0.5) * resolution
        g[(xx - cx) ** 2 + (yy - cy) ** 2 <= 0.3**2] = WALL
    return g


def write_map(
    directory: Path,
    grid: np.ndarray,
    *,
    resolution: float = 0.05,
    origin: tuple[float, float, float] = (-5.0, -3.0, 0.0),
    name: str = "building",
) -> Path:
    """Write ``grid`` as map_server files (``name``.pgm P5 + ``name``.yaml); the yaml path."""
    rows, cols = grid.shape
    (directory / f"{name}.pgm").write_bytes(
        b"P5\n# CREATOR: scanseg test\n%d %d\n255\n" % (cols, rows) + grid.tobytes()
    )
    yaml = directory / f"{name}.yaml"
    yaml.write_text(
        f"image: {name}.pgm\nresolution: {resolution:.6f}\n"
        f"origin: [{origin[0]:.6f}, {origin[1]:.6f}, {origin[2]:.6f}]\n"
        "negate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n\n"
    )
    return yaml


@pytest.fixture(scope="module")
def building(tmp_path_factory) -> Path:
    return write_map(tmp_path_factory.mktemp("map"), building_grid())


def test_map_yaml_flow_and_block_lists_comments_and_quotes():
    doc = parse_map_yaml(
        "# saved by map_saver\nimage: 'my map.pgm'   # quoted\nmode: trinary\n"
        "resolution: 0.05\norigin:\n  - -1.5\n  - 2\n  - 0.0\nnegate: 0\n"
    )
    assert doc == {
        "image": "my map.pgm",
        "mode": "trinary",
        "resolution": "0.05",
        "origin": ["-1.5", "2", "0.0"],
        "negate": "0",
    }
    with pytest.raises(ConfigError, match="not 'key: value'"):
        parse_map_yaml("image map.pgm\n")


def test_pgm_binary_text_and_16_bit_read_alike(tmp_path):
    grid = np.array([[0, 128, 255], [254, 205, 1]], dtype=np.uint8)
    (tmp_path / "a.pgm").write_bytes(b"P5 3 2 255\n" + grid.tobytes())
    (tmp_path / "b.pgm").write_bytes(b"P2\n# c\n3 2\n255\n0 128 255\n254 205 1\n")
    wide = grid.astype(">u2") * 257
    (tmp_path / "c.pgm").write_bytes(b"P5\n3 2\n65535\n" + wide.tobytes())
    for name in "abc":
        assert np.array_equal(read_pgm(tmp_path / f"{name}.pgm"), grid)
    (tmp_path / "d.png").write_bytes(b"\x89PNG\r\n")
    with pytest.raises(ConfigError, match="not a PGM"):
        read_pgm(tmp_path / "d.png")


def test_grid_walls_are_cell_faces_in_world_metres():
    occ = np.zeros((4, 5), dtype=bool)
    occ[1:3, 1:4] = True  # a 3 x 2 block, rows 1-2 from the top = grid rows 1-2 from the bottom
    walls = grid_walls(occ, 0.5, (10.0, 20.0, 0.0))
    got = {tuple(np.round(w.reshape(4), 9)) for w in walls}
    assert got == {
        (10.5, 20.5, 12.0, 20.5),  # bottom face
        (10.5, 21.5, 12.0, 21.5),  # top face
        (10.5, 20.5, 10.5, 21.5),  # west
        (12.0, 20.5, 12.0, 21.5),  # east
    }
    turned = grid_walls(occ, 0.5, (0.0, 0.0, math.pi / 2))  # yaw turns the map about its origin
    assert {tuple(np.round(w[0], 9)) for w in turned} >= {(-0.5, 0.5)}


def test_building_map_is_a_scene(building):
    meta = read_map_yaml(building)
    assert meta.resolution == 0.05 and meta.origin == (-5.0, -3.0, 0.0)
    scene = resolve_scene(str(building))
    assert scene.kind == "occupancy-grid" and scene.name == "building"
    x0, y0, x1, _ = scene.bounds()
    assert (x0, y0) == pytest.approx((-5.0, -3.0)) and x1 == pytest.approx(31.0)  # east: unknown
    lengths = np.hypot(*(scene.walls[:, 1] - scene.walls[:, 0]).T)
    assert lengths.max() == pytest.approx(36.0)  # the outer wall's inside face is one wall
    assert scene.n_walls > 300  # the slanted wall and the pillars are staircases of faces
    (pose,) = scene.poses  # in free space, deep in a room or the corridor
    sim = SceneSimulator(scene, BeamGeometry.lms100(0.5), pose=pose, seed=3)
    scan = sim.scan(0)
    assert np.isfinite(scan.ranges).mean() > 0.9
    assert any(t.length > 2.0 for t in scan.truth)


def test_a_beam_hits_the_wall_where_the_map_has_it(building):
    scene = load_occupancy_scene(building)
    # in the corridor (world y = 11 - 3 = 8 m), facing +x; the east wall's inside face: x = 30.85
    pose = Pose(10.0, 8.0, 0.0)
    scan = SceneSimulator(scene, BeamGeometry.lms100(0.5), pose=pose).scan(0)
    ahead = int(np.argmin(np.abs(scan.angles)))
    assert scan.true_ranges[ahead] == pytest.approx(30.85 - 10.0, abs=1e-9)
    left = int(np.argmin(np.abs(scan.angles - math.pi / 2)))  # north corridor wall: y = 9 - 3
    assert scan.true_ranges[left] == pytest.approx(1.0, abs=1e-9)


def test_sweep_caster_equals_brute_force(building):
    rng = np.random.default_rng(7)
    g = BeamGeometry.lms100(0.25)
    for scene in (builtin_scene("office"), load_occupancy_scene(building)):
        x0, y0, x1, y1 = scene.bounds()
        for _ in range(20):
            x, y, th = rng.uniform(x0, x1), rng.uniform(y0, y1), rng.uniform(-4.0, 4.0)
            a = th + g.angles()
            dirs = np.stack([np.cos(a), np.sin(a)], axis=1)
            want = cast_rays(np.array([x, y]), dirs, scene.walls)
            got = cast_beams(
                np.array([x, y]), dirs, th + g.angle_min, g.angle_increment, scene.walls
            )
            assert np.array_equal(got[0], want[0]) and np.array_equal(got[1], want[1])


def test_walk_at_a_speed(tmp_path):
    (tmp_path / "route.txt").write_text("# x y [deg]\n0 0\n2, 0\n2 1 90\n")
    wps = load_waypoints(tmp_path / "route.txt")
    assert wps == [(0.0, 0.0, None), (2.0, 0.0, None), (2.0, 1.0, 90.0)]
    poses = walk(wps, 0.5, 50.0, turn_rate=90.0)
    steps = [math.hypot(b.x - a.x, b.y - a.y) for a, b in itertools.pairwise([*poses, poses[0]])]
    assert max(steps) == pytest.approx(0.01)  # 0.5 m/s at 50 Hz, and back to the start
    turns = [
        abs((b.theta - a.theta + math.pi) % (2 * math.pi) - math.pi)
        for a, b in itertools.pairwise([*poses, poses[0]])
    ]
    assert max(turns) == pytest.approx(math.radians(1.8))  # 90 deg/s at 50 Hz
    assert poses[0] == Pose(0.0, 0.0, 0.0)  # facing along the first leg
    assert any(p == Pose(2.0, 0.0, math.pi / 2) for p in poses)  # turned on the spot
    with pytest.raises(ConfigError, match="not numbers"):
        (tmp_path / "bad.txt").write_text("1 2\nx y\n")
        load_waypoints(tmp_path / "bad.txt")


def test_fake_sensor_walks_a_building(fake_lms_factory, building):
    fs = fake_lms_factory(scene=str(building), path=[(5.0, 8.0), (20.0, 8.0)], speed=0.5)
    with RawClient(fs.port) as c:
        c.send(b"\x02sEN LMDscandata 1\x03")
        scans = c.scans(10)
    poses = [fs.truth(s.scan_counter) for s in scans]
    poses = [p.pose for p in poses if p is not None]
    assert len(poses) >= 5
    dx = [b.x - a.x for a, b in itertools.pairwise(poses)]
    assert dx == pytest.approx([0.01] * len(dx))  # 0.5 m/s, one pose per 20 ms scan
    assert all(s.channel("DIST1").values.shape == (541,) for s in scans)
