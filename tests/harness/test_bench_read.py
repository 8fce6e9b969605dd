"""``scanseg bench read``: a generated CARMEN log, read alone and read + segmented."""

from __future__ import annotations

import json

import pytest

from driver.captures import read_laser_scans
from harness.bench.read import main, write_carmen_log


def test_generated_log_is_what_the_reader_reads(tmp_path):
    path = tmp_path / "office.log"
    write_carmen_log(path, 30, 361)
    scans = list(read_laser_scans(path))
    assert len(scans) == 30 and scans[0].n_beams == 361
    assert scans[0].angles[0] == -scans[0].angles[-1]
    assert scans[29].stamp == 0.04 * 29


def test_json_numbers_are_measured(capsys):
    assert main(["--scans", "40", "--beams", "180", "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["scans"] == 40 and res["beams"] == 180 and res["skipped"] == 0
    assert res["format"] == "CARMEN log (FLASER)" and res["method"] == "hybrid"
    assert res["read_s"] > 0 and res["read_segment_s"] > 0 and res["lines"] > 40
    assert res["read_scans_per_s"] == pytest.approx(40 / res["read_s"], rel=0.01)
