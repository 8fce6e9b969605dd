"""``scanseg segment FILE``: every scan of a real capture, as text or JSON lines."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from segmenter import make_segmenter
from service.cli.main import main
from service.cli.segment import capture_scans, decimation

DATA = Path(__file__).resolve().parents[1] / "data"
PCAPNG = DATA / "sick_scan_xd__example.pcapng"  # TiM 811 beams at 1/3 deg
LMS511 = DATA / "sick_scan_xd__20210302_lms511.pcapng.json"
MRS = DATA / "sick_scan_xd__mrs1xxx_test01_tcp_data.json"  # near-field clutter at 0.4 m
TIM781S = DATA / "sick_scan_xd__20210125-tim781s-scandata.pcapng.json"


def test_capture_scans_are_si_sensor_frame() -> None:
    ranges, angles, step = next(capture_scans(str(LMS511)))
    assert ranges.shape == angles.shape == (1141,)
    assert step == pytest.approx(math.radians(1 / 6), rel=1e-3)
    assert angles[1] - angles[0] == pytest.approx(step)
    assert -math.pi <= angles[0] < angles[-1] <= math.pi
    valid = ranges[~np.isnan(ranges)]
    assert valid.size > 500 and valid.min() > 0.0 and valid.max() < 80.0


def test_segment_jsonl_one_object_per_scan(capsys) -> None:
    assert main(["segment", str(LMS511), "--format", "jsonl"]) == 0
    rows = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert len(rows) > 100
    assert [r["scan"] for r in rows] == list(range(len(rows)))
    assert all(r["beams"] == 1141 for r in rows)
    assert sum(len(r["lines"]) for r in rows) > len(rows)  # real rooms have walls
    for line in rows[0]["lines"]:
        assert len(line["start"]) == 2 and len(line["end"]) == 2
        assert line["rho"] >= 0 and line["n_inliers"] >= 2
        assert 0 <= line["first_beam"] <= line["last_beam"] < 1141


def test_segment_step_and_method(capsys) -> None:
    assert main(["segment", str(LMS511), "--step", "0.5", "--method", "split-merge"]) == 0
    assert capsys.readouterr().out.startswith("scan 0: 381 beams, ")
    assert main(["segment", str(LMS511), "--step", "0.25"]) == 2
    assert "whole multiple" in capsys.readouterr().err


def test_segment_pcapng_at_one_degree(capsys) -> None:
    assert main(["segment", str(PCAPNG), "--step", "1"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("scan 0: 271 beams, ") and out.count("scan ") > 100


def test_segment_missing_file_is_a_runtime_error(tmp_path, capsys) -> None:
    assert main(["segment", str(tmp_path / "nope.pcapng")]) == 1
    assert capsys.readouterr().err.startswith("error: ")


def test_decimation() -> None:
    assert decimation(math.radians(0.25), None) == 1
    assert decimation(math.radians(0.25), 1.0) == 4
    assert decimation(math.radians(1 / 3), 1.0) == 3
    with pytest.raises(ValueError):
        decimation(math.radians(0.5), 0.75)
    with pytest.raises(ValueError):
        decimation(math.radians(0.5), -1.0)


def _grazing(ln) -> bool:
    """Whether every beam meets the line at less than 6 deg (its ends' ranges, its normal
    distance rho; the foot of the normal outside the segment)."""
    return ln.rho < math.sin(math.radians(6.0)) * min(math.hypot(*ln.start), math.hypot(*ln.end))


def test_a_line_along_the_beams_is_not_a_line() -> None:
    # scan 54: a 3 cm object at 0.33 m (beams 405-420) and the mixed pixels trailing behind it
    # to the wall at 1 m fit one 0.56 m "line" that runs along the beams
    scans = list(capture_scans(str(TIM781S)))
    ranges, angles, _ = scans[54]
    unfiltered = make_segmenter("hybrid", min_grazing_deg=0.0)(ranges, angles)
    assert [(ln.first_beam, ln.last_beam) for ln in unfiltered if _grazing(ln)] == [(405, 424)]
    for method in ("hybrid", "split-merge"):
        segment = make_segmenter(method)
        for ranges, angles, _ in scans:
            assert not [ln for ln in segment(ranges, angles) if _grazing(ln)]


def test_near_field_radial_smear_is_not_a_line() -> None:
    # in this scan beams 34-58 read 0.37-0.45 m at random: points strung along the beams
    ranges, angles, _ = next(capture_scans(str(MRS)))
    for method in ("hybrid", "split-merge"):
        for ln in make_segmenter(method, rng=0)(ranges, angles):
            span = angles[ln.last_beam] - angles[ln.first_beam]
            r = min(ranges[ln.first_beam], ranges[ln.last_beam])
            assert ln.length >= 0.5 * r * span, ln
