"""The per-scan path of ``scanseg serve`` (segment -> lines and scan messages -> msgpack) keeps
no memory from one scan to the next: Python's traced memory is flat over many scans."""

from __future__ import annotations

import gc
import tracemalloc

from segmenter import Segmenter
from service import schema
from service.cli.serve import make_segment
from service.lines_packer import LinesPacker
from service.sources import SyntheticSource

#: scans run before measuring (caches, free lists, allocator pools)
WARM = 150
#: scans between the two measurements
SCANS = 600
#: traced growth allowed over SCANS scans: a leak of ~440 B per scan or more exceeds it
LIMIT_BYTES = 256 * 1024


_PACKER = LinesPacker("mem")


def _one(src: SyntheticSource, segment: Segmenter, i: int) -> None:
    scan = src.make_scan(i)
    rows = segment.rows(scan.ranges, scan.angles)
    _PACKER.pack(rows, scan, i)
    schema.LinesMsg.from_lines(rows.lines(), scan, "mem", seq=i, scan_seq=i).to_msgpack()
    schema.ScanMsg.from_scan(scan, "mem", i).to_msgpack()


def test_per_scan_path_keeps_no_memory() -> None:
    src = SyntheticSource("office", rate_hz=50.0, cache=8)
    segment = make_segment("hybrid")
    for i in range(WARM):
        _one(src, segment, i)
    tracemalloc.start(1)
    try:
        for i in range(WARM, 2 * WARM):
            _one(src, segment, i)
        gc.collect()
        before = tracemalloc.get_traced_memory()[0]
        for i in range(2 * WARM, 2 * WARM + SCANS):
            _one(src, segment, i)
        gc.collect()
        after = tracemalloc.get_traced_memory()[0]
    finally:
        tracemalloc.stop()
    assert after - before < LIMIT_BYTES, f"{after - before} B kept over {SCANS} scans"
