"""``scanseg bench segment``: real numbers in the documented JSON shape."""

from __future__ import annotations

import json

from service.cli.main import main


def test_bench_segment_json_on_scenes(capsys) -> None:
    assert main(["bench", "segment", "--json", "--scans", "2", "--repeat", "1"]) == 0
    rows = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert [r["beams"] for r in rows] == [271, 541, 1081]
    for r in rows:
        assert set(r) == {
            "method",
            "beams",
            "scans",
            "ms_per_scan",
            "p99_ms",
            "cpu_ms",
            "cpu_p99_ms",
            "scans_per_s",
            "cold_start_s",
        }
        assert r["method"] == "hybrid" and r["scans"] == 2
        assert 0 < r["ms_per_scan"] <= r["p99_ms"] and r["scans_per_s"] > 0
        assert 0 < r["cpu_ms"] <= r["cpu_p99_ms"]
        # a new process: import segmenter and the first scan (the kernel loaded from the cache)
        assert 0 < r["cold_start_s"] < 60


def test_bench_segment_every_method_and_bad_usage(capsys) -> None:
    assert (
        main(["bench", "segment", "--json", "--method", "all", "--scans", "1", "--repeat", "1"])
        == 0
    )
    rows = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert len(rows) == 12
    assert {r["method"] for r in rows} == {"hybrid", "split", "split-merge", "ransac"}
    assert main(["bench", "segment", "--scans", "0"]) == 2
    assert capsys.readouterr().err.startswith("error: ")


def test_bench_segment_paced_adds_the_paced_figures(capsys) -> None:
    argv = ["bench", "segment", "--json", "--scans", "2", "--repeat", "1", "--paced", "2"]
    assert main(argv) == 0
    rows = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert len(rows) == 3
    for r in rows:
        assert r["paced_ms"] == 2.0
        assert 0 < r["paced_ms_per_scan"] <= r["paced_p90_ms"]
    assert main(["bench", "segment", "--paced", "-1"]) == 2
    assert "--paced" in capsys.readouterr().err
