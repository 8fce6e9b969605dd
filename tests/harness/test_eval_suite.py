"""``scanseg eval``: the tuning and validation sets, their disjoint seeds, the tables, --param."""

from __future__ import annotations

import io
import json
from dataclasses import replace

import numpy as np
import pytest

from harness.eval_suite import (
    SETS,
    SUITES,
    Progress,
    Suite,
    make_cases,
    parse_params,
    run_suite,
    seed_stream,
)
from scanseg.errors import ConfigError
from service.cli.main import main
from tests.harness.test_evaluation import line  # a real Line through two points

QUICK = SUITES["quick"]
#: argv of a small run: 9 kinds x 1 scene x 1 pose x 2 beam counts x 2 spurious ratios per set
SMALL = ["eval", "--suite", "quick", "--per-kind", "1", "--poses", "1"]


def _strip_timing(doc):
    if isinstance(doc, dict):
        return {k: _strip_timing(v) for k, v in doc.items() if k != "ms_per_scan"}
    if isinstance(doc, list):
        return [_strip_timing(v) for v in doc]
    return doc


def test_the_two_sets_share_no_scene_pose_or_noise_draw():
    """Over the default suite's scenes and poses (one beam count and spurious ratio: the others
    reuse the same scenes, poses and noise streams)."""
    suite = replace(SUITES["default"], spurious=(0.02,), beams=(271,))
    tuning = list(make_cases(suite, seed=0, set_name="tuning"))
    validation = list(make_cases(suite, seed=0, set_name="validation"))
    assert len(tuning) == len(validation) == suite.n_scans
    assert {c.set_name for c in tuning} == {"tuning"}
    # every draw of a set comes from a stream that starts with the set's id
    assert {c.noise_seed[0] for c in tuning} == {SETS["tuning"]}
    assert {c.noise_seed[0] for c in validation} == {SETS["validation"]}
    assert {c.noise_seed for c in tuning}.isdisjoint({c.noise_seed for c in validation})
    assert seed_stream("tuning", 0, 0)[0] != seed_stream("validation", 0, 0)[0]

    def scene_key(c):
        return c.scan.true_ranges.tobytes()  # the scene as this pose sees it

    assert {scene_key(c) for c in tuning}.isdisjoint({scene_key(c) for c in validation})
    assert {c.scan.pose for c in tuning}.isdisjoint({c.scan.pose for c in validation})
    noise_t = {(c.scan.ranges - c.scan.true_ranges).round(6).tobytes() for c in tuning}
    noise_v = {(c.scan.ranges - c.scan.true_ranges).round(6).tobytes() for c in validation}
    assert noise_t.isdisjoint(noise_v)
    # and a seed of one set never gives the other set's draws
    assert {c.scan.pose for c in make_cases(suite, seed=1, set_name="tuning")}.isdisjoint(
        {c.scan.pose for c in validation}
    )
    with pytest.raises(ConfigError):
        seed_stream("test", 0, 0)


def test_a_set_uses_the_same_poses_and_noise_for_every_configuration():
    cases = list(make_cases(QUICK, seed=5, set_name="validation"))
    assert len(cases) == QUICK.n_scans
    office0 = [c for c in cases if c.scene == "office" and c.scene_index == 0]
    poses: dict[tuple, list] = {}
    for c in office0:
        poses.setdefault((c.beams, c.spurious), []).append(c.scan.pose)
    assert len(poses) == 4
    first = next(iter(poses.values()))
    assert all(p == first for p in poses.values())
    again = list(make_cases(QUICK, seed=5, set_name="validation"))
    np.testing.assert_array_equal(again[3].scan.ranges, cases[3].scan.ranges)
    other = list(make_cases(QUICK, seed=6, set_name="validation"))
    assert other[0].scan.pose != cases[0].scan.pose


def test_filters_pick_the_same_scans_as_the_whole_suite():
    whole = [c for c in make_cases(QUICK, seed=2) if c.scene == "hall"]
    only = list(make_cases(replace(QUICK, scenes=("hall",), beams=(541,), spurious=(0.05,)), 2))
    same = [c for c in whole if c.beams == 541 and c.spurious == 0.05]
    assert [c.scan.pose for c in only] == [c.scan.pose for c in same]
    np.testing.assert_array_equal(only[1].scan.ranges, same[1].scan.ranges)


def test_run_suite_with_a_local_segmenter():
    """The harness works with any segmenter of the API: here a crude one that fits one line
    through each run of 10 consecutive valid beams."""

    def factory(method, rng):
        def segment(ranges, angles):
            out = []
            ok = np.isfinite(ranges)
            for i in range(0, len(ranges) - 9, 10):
                if ok[i : i + 10].all():
                    r, a = ranges[i : i + 10], angles[i : i + 10]
                    s = (float(r[0] * np.cos(a[0])), float(r[0] * np.sin(a[0])))
                    e = (float(r[-1] * np.cos(a[-1])), float(r[-1] * np.sin(a[-1])))
                    out.append(line(s, e, i, i + 9))
            return out

        return segment

    suite = Suite("tiny", scenes=("corridor",), beams=(541,), spurious=(0.0,), per_kind=2, poses=1)
    res = run_suite(suite, ["chunks"], factory, seed=1, set_name="validation")
    t = res.by_config[("chunks", 541, 0.0)]
    assert t.scans == 2 and t.expected > 0 and t.extracted > 0
    assert t.matched < t.expected  # 10-beam chunks rarely cover half a wall
    assert res.by_method["chunks"] == t == res.by_scene[("chunks", "corridor")]
    assert res.by_config_scene[("chunks", 541, 0.0, "corridor")] == t
    assert res.set_name == "validation"


def test_eval_json_has_both_sets_and_is_deterministic(capsys):
    argv = [*SMALL, "--json", "--method", "hybrid", "--method", "ransac", "--seed", "3"]
    assert main(argv) == 0
    out, err = capsys.readouterr()
    doc = json.loads(out)
    assert "eval: " in err and "(100%)" in err  # progress on stderr, not a tty here
    assert doc["suite"] == "quick" and doc["seed"] == 3 and doc["params"] == {}
    assert doc["rule"]["angle_tol_deg"] == 3.0 and doc["rule"]["dist_tol"] == 0.06
    assert doc["methods"] == ["hybrid", "ransac"]
    assert doc["config"]["scans_per_method"] == 9 * 1 * 1 * 2 * 2
    assert list(doc["sets"]) == ["tuning", "validation"]
    for name, d in doc["sets"].items():
        assert d["set"] == name
        rows = d["rows"]
        assert {(r["method"], r["beams"], r["spurious"]) for r in rows} == {
            (m, b, s) for m in ("hybrid", "ransac") for b in (271, 541) for s in (0.02, 0.05)
        }
        for r in rows:
            assert r["scans"] == 9 and r["expected"] > 0
            assert 0.0 <= r["true_pos"] <= 1.0 and 0.0 <= r["false_pos"] <= 1.0
        hy = [r for r in rows if r["method"] == "hybrid"]
        (tot,) = [t for t in d["by_method"] if t["method"] == "hybrid"]
        assert tot["expected"] == sum(r["expected"] for r in hy)
        assert tot["true_pos"] == pytest.approx(sum(r["matched"] for r in hy) / tot["expected"])
        assert {t["scene"] for t in d["by_scene"]} == set(QUICK.scenes)
        # issue 19's targets: 2 and 5 % at the beam counts measured, with the worst kind
        targets = d["targets"]
        assert [(g["beams"], g["spurious"]) for g in targets] == [
            (271, 0.02),
            (541, 0.02),
            (271, 0.05),
            (541, 0.05),
        ]
        for g in targets:
            kinds = [
                k["false_pos"]
                for k in d["by_config_scene"]
                if (k["method"], k["beams"], k["spurious"]) == ("hybrid", g["beams"], g["spurious"])
            ]
            assert len(kinds) == 9 and g["worst_kind_false_pos"] == max(kinds)
            assert g["met"] == (
                g["true_pos"] >= g["true_pos_min"]
                and g["false_pos"] <= g["false_pos_max"]
                and g["worst_kind_false_pos"] <= 0.06
            )
    assert _strip_timing(doc["sets"]["tuning"]) != _strip_timing(doc["sets"]["validation"])
    assert main(argv) == 0
    again = json.loads(capsys.readouterr().out)
    assert _strip_timing(again) == _strip_timing(doc)
    # a set's numbers do not depend on the other set or on other methods running
    assert main([*SMALL, "--json", "--method", "ransac", "--seed", "3", "--set", "validation"]) == 0
    alone = json.loads(capsys.readouterr().out)
    assert list(alone["sets"]) == ["validation"]
    assert _strip_timing(alone["sets"]["validation"]["rows"]) == _strip_timing(
        [r for r in doc["sets"]["validation"]["rows"] if r["method"] == "ransac"]
    )


def test_eval_table_prints_tuning_then_validation_and_usage_errors(capsys):
    assert main([*SMALL, "--method", "split", "--step", "1"]) == 0
    out = capsys.readouterr().out
    assert out.index("== tuning set ==") < out.index("== validation set ==")
    assert "TruePos" in out and "FalsePos" in out and "ms/scan" in out
    assert out.count("\nsplit ") == 2 * (2 + 1 + 9)
    assert main(["eval", "--method", "magic"]) == 2
    assert "unknown method 'magic'" in capsys.readouterr().err
    for argv in (
        ["--suite", "nope"],
        ["--seed", "-1"],
        ["--step", "0.3"],
        ["--spurious", "1.5"],
        ["--scene", "garage"],
        ["--poses", "0"],
        ["--per-kind", "0"],
        ["--set", "none"],
        ["--set", "test"],
        ["--param", "d_maxx=0.1"],
    ):
        assert main(["eval", *argv]) == 2, argv


def test_param_values_are_typed_and_reach_the_segmenter(capsys):
    assert parse_params(["d_max=0.04", "n_min=10", " min_length = 0.5 "]) == {
        "d_max": 0.04,
        "n_min": 10,
        "min_length": 0.5,
    }
    assert isinstance(parse_params(["n_min=10"])["n_min"], int)
    assert isinstance(parse_params(["d_max=1"])["d_max"], float)
    for bad in (["d_maxx=0.1"], ["n_min=8.5"], ["d_max=abc"], ["d_max"], ["=3"], ["d_max=-1"]):
        with pytest.raises(ConfigError):
            parse_params(bad)
    with pytest.raises(ConfigError, match="unknown segmenter parameter 'd_maxx'"):
        parse_params(["d_maxx=0.1"])
    # min_length above every wall: nothing is extracted
    argv = [*SMALL, "--json", "--method", "hybrid", "--set", "tuning", "--step", "1"]
    assert main([*argv, "--param", "min_length=100"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["params"] == {"min_length": 100.0}
    assert all(r["extracted"] == 0 for r in doc["sets"]["tuning"]["rows"])
    assert main([*argv, "--scene", "office", "--spurious", "0.02"]) == 0
    default = json.loads(capsys.readouterr().out)
    assert default["sets"]["tuning"]["rows"][0]["extracted"] > 0


def test_progress_bar_on_a_terminal_and_in_a_log():
    class Tty(io.StringIO):
        def isatty(self):
            return True

    tty = Tty()
    p = Progress(3, tty)
    for _ in range(3):
        p.step("hybrid office 541 2%")
    p.done()
    text = tty.getvalue()
    assert text.startswith("\r[") and "3/3" in text and text.endswith("\n")
    log = io.StringIO()
    p = Progress(20, log)
    for _ in range(20):
        p.step()
    lines = log.getvalue().splitlines()
    assert len(lines) == 10 and lines[-1].startswith("eval: 20/20 scans (100%)")


def test_worst_scans_name_set_scene_and_pose(capsys):
    argv = [*SMALL, "--json", "--method", "hybrid", "--scene", "lab", "--worst", "2"]
    assert main([*argv, "--step", "0.5", "--spurious", "0.05"]) == 0
    doc = json.loads(capsys.readouterr().out)
    for name in ("tuning", "validation"):
        worst = doc["sets"][name]["worst"]
        assert len(worst) == 1  # one scan per set in this narrowed suite
        assert worst[0]["set"] == name and worst[0]["scene"] == "lab"
