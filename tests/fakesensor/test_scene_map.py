"""Scene maps: the JSON map file format, builder primitives, paths and clutter."""

from __future__ import annotations

import itertools
import json
import math
from pathlib import Path

import numpy as np
import pytest

from driver.errors import ConfigError
from fakesensor.scene import (
    Pose,
    SceneBuilder,
    add_clutter,
    builtin_scene,
    interpolate_path,
    load_scene,
    merge_collinear,
    resolve_scene,
    scene_from_dict,
    scene_to_dict,
)
from fakesensor.scene.mapfile import EXAMPLE_MAP

EXAMPLE = Path(EXAMPLE_MAP)


def _doc(**kw):
    doc = {"format": "scanseg-scene", "version": 1, "name": "t"}
    doc.update(kw)
    return doc


def test_example_map_file_loads():
    scene = load_scene(EXAMPLE)
    assert scene.name == "example-room"
    # 5 + 2 polyline segments, 2 walls, 2 boxes of 4, a 16-gon
    assert scene.n_walls == 5 + 2 + 8 + 16
    assert scene.bounds() == pytest.approx((0.0, 0.0, 8.0, 9.0))
    assert scene.poses[0] == Pose(1.5, 1.5, math.radians(30))
    assert resolve_scene(str(EXAMPLE)).n_walls == scene.n_walls
    assert resolve_scene("hall").name == "hall"


def test_primitives_have_the_documented_shapes():
    scene = scene_from_dict(
        _doc(
            boxes=[{"center": [1, 2], "size": [2.0, 1.0], "angle_deg": 90}],
            polygons=[{"center": [0, 0], "radius": 1.0, "sides": 6}],
        )
    )
    box, hexagon = scene.walls[:4], scene.walls[4:]
    np.testing.assert_allclose(np.sort(np.hypot(*(box[:, 1] - box[:, 0]).T)), [1, 1, 2, 2])
    # turned by 90 deg: 2 m along y
    assert box[:, :, 1].min() == pytest.approx(1.0) and box[:, :, 1].max() == pytest.approx(3.0)
    np.testing.assert_allclose(np.hypot(*hexagon.reshape(-1, 2).T), 1.0)
    np.testing.assert_allclose(np.hypot(*(hexagon[:, 1] - hexagon[:, 0]).T), 1.0)


def test_round_trip_through_a_file(tmp_path):
    scene = builtin_scene("office")
    path = tmp_path / "office.json"
    path.write_text(json.dumps(scene_to_dict(scene)))
    again = load_scene(path)
    np.testing.assert_allclose(again.walls, scene.walls)
    assert [(p.x, p.y) for p in again.poses] == [(p.x, p.y) for p in scene.poses]
    np.testing.assert_allclose([p.theta for p in again.poses], [p.theta for p in scene.poses])


@pytest.mark.parametrize(
    "doc, words",
    [
        ({"format": "other", "version": 1, "name": "t", "walls": [[0, 0, 1, 0]]}, "format"),
        (_doc(version=2, walls=[[0, 0, 1, 0]]), "version"),
        (_doc(name="", walls=[[0, 0, 1, 0]]), "name"),
        (_doc(), "no segments"),
        (_doc(walls=[[0, 0, 1]]), "walls[0]"),
        (_doc(walls=[[0, 0, 1, float("nan")]]), "finite"),
        (_doc(walls=[[0, 0, 1, True]]), "finite"),
        (_doc(wals=[[0, 0, 1, 0]]), "unknown keys"),
        (_doc(boxes=[{"center": [0, 0]}]), "missing"),
        (_doc(boxes=[{"center": [0, 0], "size": [1, -1]}]), "sizes"),
        (_doc(polylines=[{"points": [[0, 0]]}]), ">= 2"),
        (_doc(polylines=[{"points": [[0, 0], [1, 1]], "closed": 1}]), "true or false"),
        (_doc(polygons=[{"center": [0, 0], "radius": 1, "sides": 2}]), "sides"),
        (_doc(walls=[[0, 0, 1, 0]], poses=[[0, 0]]), "poses[0]"),
    ],
)
def test_bad_map_documents_are_config_errors(doc, words):
    with pytest.raises(ConfigError, match=None) as info:
        scene_from_dict(doc)
    assert words in str(info.value)


def test_bad_files_are_config_errors(tmp_path):
    with pytest.raises(ConfigError, match="cannot read"):
        load_scene(tmp_path / "missing.json")
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(ConfigError, match="not valid JSON"):
        load_scene(bad)
    with pytest.raises(ConfigError, match="neither a built-in scene"):
        resolve_scene(str(tmp_path / "nope"))


def test_collinear_touching_walls_are_joined():
    walls = np.array(
        [
            [[0, 0], [1, 0]],
            [[1, 0], [3, 0]],
            [[2, 0], [2.5, 0]],  # one wall
            [[3.5, 0], [4, 0]],  # same line, after a gap: separate
            [[0, 1], [1, 1]],
        ],
        dtype=float,
    )
    out = merge_collinear(walls)
    assert out.shape == (3, 2, 2)
    np.testing.assert_allclose(out[0], [[0, 0], [3, 0]])
    np.testing.assert_allclose(out[1], [[3.5, 0], [4, 0]])
    # a polyline with a straight vertex becomes one wall
    b = SceneBuilder("p").polyline([(0, 0), (1, 1), (2, 2), (2, 3)])
    assert b.build().n_walls == 2


def test_collinear_joining_scales_to_big_maps():
    # 40 lines of 50 touching 1 m pieces, shuffled, some reversed; plus 500 stray segments
    rng = np.random.default_rng(3)
    pieces = [
        [[x, 2.0 * y], [x + 1.0, 2.0 * y]][:: 1 if (x + y) % 3 else -1]
        for y in range(40)
        for x in range(50)
    ]
    stray = rng.uniform(0.1, 0.9, size=(500, 2, 2)) + rng.integers(0, 40, (500, 1, 1)) * 2.0
    walls = np.concatenate([np.array(pieces, dtype=float), stray])[rng.permutation(2500)]
    out = merge_collinear(walls)
    assert out.shape[0] == 40 + 500
    lengths = np.sort(np.hypot(*(out[:, 1] - out[:, 0]).T))
    np.testing.assert_allclose(lengths[-40:], 50.0)


def test_interpolate_path():
    a, b = Pose(0, 0, 0), Pose(1, 0, math.pi / 2)
    open_ = interpolate_path([a, b], spacing=0.1, loop="open")
    assert open_[0] == a and open_[-1] == b
    steps = np.hypot(np.diff([p.x for p in open_]), np.diff([p.y for p in open_]))
    assert steps.max() <= 0.1 + 1e-12
    assert (
        max(abs(q.theta - p.theta) for p, q in itertools.pairwise(open_)) <= math.radians(2) + 1e-12
    )
    bounce = interpolate_path([a, b], spacing=0.1, loop="bounce")
    assert bounce[0] == a and b in bounce and bounce[-1] != a
    assert abs(bounce[-1].x - a.x) <= 0.1 + 1e-12
    # headings turn the short way round
    wrap = interpolate_path(
        [Pose(0, 0, math.radians(170)), Pose(0, 0, math.radians(-170))], loop="open"
    )
    assert len(wrap) == 11  # 20 deg in 2 deg steps, not 340 deg
    assert all(math.cos(p.theta) < -0.98 for p in wrap)
    with pytest.raises(ConfigError):
        interpolate_path([a], loop="spiral")
    with pytest.raises(ConfigError):
        interpolate_path([])


def test_clutter_is_deterministic_and_keeps_poses_clear():
    scene = builtin_scene("hall")
    a = add_clutter(scene, 5, n_objects=12)
    b = add_clutter(scene, 5, n_objects=12)
    c = add_clutter(scene, 6, n_objects=12)
    np.testing.assert_array_equal(a.walls, b.walls)
    assert not np.array_equal(a.walls[scene.n_walls :], c.walls[scene.n_walls :])
    np.testing.assert_array_equal(a.walls[: scene.n_walls], scene.walls)  # old indices kept
    extra = a.walls[scene.n_walls :].reshape(-1, 2)
    assert extra.shape[0] >= 12 * 3 * 2
    for p in scene.poses:
        assert np.hypot(*(extra - p.position).T).min() > 0.7 - 0.4
    assert add_clutter(scene, 1, n_objects=0) is scene
