"""A scan's lines depend on that scan and the base seed only: not on the scans segmented before it,
the segmenter object, the thread, the process, or the float type of the ranges."""

from __future__ import annotations

import json
import threading
from pathlib import Path

import numpy as np
import pytest

from segmenter import METHODS, make_segmenter
from segmenter.errors import SegmenterError
from segmenter.methods import scan_seed
from service.cli.main import main
from service.cli.segment import capture_scans

from .synth import angles, cast

LMS511 = Path(__file__).resolve().parents[1] / "data" / "sick_scan_xd__20210302_lms511.pcapng.json"
ROOM = [((4, -3), (4, 3)), ((4, 3), (-2, 3)), ((-2, 3), (-2, -3)), ((-2, -3), (4, -3))]


def key(lines) -> list[tuple]:
    return [(ln.first_beam, ln.last_beam, ln.n_inliers, ln.rho, ln.alpha) for ln in lines]


def scans(n: int = 6) -> list[tuple[np.ndarray, np.ndarray]]:
    ang = angles(0.5)
    out = []
    for i in range(n):
        r = cast(ROOM, ang, sigma=0.012, seed=i)
        spurious = np.random.default_rng(100 + i).random(r.shape) < 0.05
        r[spurious] *= 0.5  # returns in front of the walls: RANSAC has outliers to draw
        out.append((r, ang))
    return out


@pytest.mark.parametrize("method", METHODS)
def test_alone_first_or_after_others_the_same_lines(method):
    data = scans()
    target = data[3]
    alone = key(make_segmenter(method)(*target))
    stream = make_segmenter(method)
    after = [key(stream(*s)) for s in data][3]
    first = make_segmenter(method)
    assert key(first(*target)) == alone
    for s in data:
        first(*s)
    assert key(first(*target)) == alone == after


def test_float32_and_float64_copies_of_a_scan_agree():
    r, a = scans(1)[0]
    r = np.round(r, 3)  # a scan as the sensor sends it: whole mm
    assert scan_seed(r.astype(np.float32)) == scan_seed(r)
    seg = make_segmenter()
    single, double = seg(r.astype(np.float32), a), seg(r, a)
    assert [k[:3] for k in key(single)] == [k[:3] for k in key(double)]
    assert np.allclose([k[3:] for k in key(single)], [k[3:] for k in key(double)], atol=1e-5)


def test_threads_agree():
    # one segmenter shared by threads from its very first scan: they all start at once (the
    # geometry is built by whichever comes first while the others may already use it)
    data = scans(4)
    want = [key(make_segmenter()(*s)) for s in data]
    for _ in range(10):
        seg = make_segmenter()
        got: dict[int, list] = {}
        start = threading.Barrier(3)

        def work(k: int, seg=seg, got=got, start=start) -> None:
            start.wait()
            got[k] = [key(seg(*s)) for s in data]

        ts = [threading.Thread(target=work, args=(k,)) for k in range(3)]
        for t in ts:
            t.start()
        for t in ts:
            t.join()
        assert all(v == want for v in got.values())


def test_base_seed_and_its_older_spelling():
    r, a = scans(1)[0]
    assert key(make_segmenter(seed=5)(r, a)) == key(make_segmenter(rng=5)(r, a))
    with pytest.raises(SegmenterError):
        make_segmenter(seed=-1)
    with pytest.raises(SegmenterError):
        make_segmenter(seed=1.5)  # type: ignore[arg-type]


def test_cli_segment_gives_each_scan_the_lines_it_has_alone(capsys):
    assert main(["segment", str(LMS511), "--format", "jsonl"]) == 0
    rows = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    captured = list(capture_scans(str(LMS511)))
    for k in (0, 10, len(rows) - 1):
        ranges, ang, _ = captured[k]
        alone = make_segmenter()(ranges, ang)
        got = rows[k]["lines"]
        assert [(ln["first_beam"], ln["last_beam"]) for ln in got] == [
            (ln.first_beam, ln.last_beam) for ln in alone
        ]
