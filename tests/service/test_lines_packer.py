"""The compiled lines packer: the bytes of ``schema.LinesMsg.pack``, bit for bit."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import msgpack
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from segmenter import make_segmenter
from segmenter.line import LineRows
from service import schema
from service.lines_packer import LinesPacker
from service.sources import SyntheticSource
from tests.service.helpers import make_test_scan

ROOT = Path(__file__).resolve().parents[2]

#: around every edge of msgpack's int encodings, and the ends of int64
EDGES = [0, 1, 127, 128, 255, 256, 65535, 65536, 2**32 - 1, 2**32, 2**63 - 1]
EDGES += [-1, -32, -33, -128, -129, -32768, -32769, -(2**31), -(2**31) - 1, -(2**63)]


def reference(rows: LineRows, scan, sensor: str, seq: int) -> bytes:
    return schema.LinesMsg.pack(rows.lines(), scan, sensor, seq, seq)


def test_the_daemons_scans_pack_as_the_schema_packs_them():
    src = SyntheticSource(step_deg=0.25)
    seg = make_segmenter("hybrid")
    packer = LinesPacker("front")
    n_lines = 0
    for i in range(6):
        scan = src.make_scan(i)
        rows = seg.rows(scan.ranges, scan.angles)
        n_lines += rows.rows.shape[0]
        got = packer.pack(rows, scan, 1000 + i)
        assert got == reference(rows, scan, "front", 1000 + i)
        back = schema.unpack_lines(got)
        assert back.scan_counter == scan.scan_counter and len(back.lines) == rows.rows.shape[0]
    assert n_lines > 30
    assert packer.pack(LineRows.empty(), scan, 7) == reference(LineRows.empty(), scan, "front", 7)
    # a scanner mounted upside down: its beams in the other order
    down = seg.rows(scan.ranges[::-1].copy(), scan.angles[::-1].copy())
    assert down.rows.shape[0] >= 4
    assert packer.pack(down, scan, 8) == reference(down, scan, "front", 8)


@st.composite
def line_rows(draw: st.DrawFn) -> LineRows:
    k = draw(st.integers(0, 20))  # 16 and more: a 3-byte array header
    floats = hnp.arrays(np.float64, (k, 7), elements=st.floats(width=64))
    covs = hnp.arrays(np.float64, (k, 2, 2), elements=st.floats(width=64))
    ints = hnp.arrays(
        np.int64,
        (k, 3),
        elements=st.one_of(st.sampled_from(EDGES), st.integers(-(2**63), 2**63 - 1)),
    )
    return LineRows(draw(floats), draw(ints), draw(covs))


@settings(max_examples=300, deadline=None)
@given(
    rows=line_rows(),
    sensor=st.text(max_size=40),
    seq=st.integers(0, 2**62),
    counter=st.integers(0, 65535),
    stamp=st.floats(width=64),
)
def test_any_rows_pack_as_the_schema_packs_them(rows, sensor, seq, counter, stamp):
    scan = make_test_scan(stamp=stamp, scan_time=-stamp, scan_counter=counter)
    got = LinesPacker(sensor).pack(rows, scan, seq)
    assert got == reference(rows, scan, sensor, seq)


def test_the_buffer_holds_the_longest_lines_and_grows():
    """Every int at its widest (9 bytes): what the buffer is sized for, exactly."""
    from service.lines_packer import _HEAD_MAX, _LINE_MAX

    packer = LinesPacker("front")
    scan = make_test_scan(scan_counter=2**40)
    # the lines' array header takes 1, 3 or 5 bytes: 4, 2 or 0 short of the bound
    for k, short in ((1, 4), (200, 2), (3, 4), (70_000, 0)):
        rows = LineRows(np.ones((k, 7)), np.full((k, 3), -(2**40), np.int64), np.ones((k, 2, 2)))
        got = packer.pack(rows, scan, 2**40)
        assert got == reference(rows, scan, "front", 2**40)
        assert len(got) + short == packer._prefix.shape[0] + _HEAD_MAX + _LINE_MAX * k
        assert len(msgpack.unpackb(got)["lines"]) == k


def test_rows_not_as_the_kernels_give_them_are_refused():
    """The compiled pass reads the arrays unchecked: other shapes, types or layouts are a typed
    error, not a read past an array's end (nor a new compilation)."""
    ok = LineRows(np.ones((2, 7)), np.ones((2, 3), np.int64), np.ones((2, 2, 2)))
    bad = [
        ok._replace(rows=np.ones((2, 6))),
        ok._replace(ints=np.ones((3, 3), np.int64)),
        ok._replace(ints=np.ones((2, 3), np.int32)),
        ok._replace(cov=np.ones((2, 2, 2), np.float32)),
        ok._replace(rows=np.ones((7, 2)).T),  # not C-contiguous
    ]
    packer = LinesPacker("front")
    for rows in bad:
        with pytest.raises(schema.SchemaError, match="line rows"):
            packer.pack_fields(rows, 1, 0.0, 0.0, 0)
    assert packer.pack_fields(ok, 1, 0.0, 0.0, 0)


def test_the_plain_python_source_writes_the_same_bytes():
    """Under ``NUMBA_DISABLE_JIT=1`` the kernel's source runs as Python: the same bytes."""
    code = (
        "import numpy as np, sys\n"
        "from service.lines_packer import LinesPacker\n"
        "from segmenter.line import LineRows\n"
        "r = LineRows(np.array([[0.5, -1.0, 2.0, 1e300, 0.1, -3.1, 0.004]]),"
        " np.array([[300, 2**33, -40]]), np.array([[[1e-4, -2e-6], [2e-6, np.nan]]]))\n"
        "sys.stdout.write(LinesPacker('s').pack_fields(r, 70000, 1.5, 1.25, 65535).hex())\n"
    )
    env = {**os.environ, "NUMBA_DISABLE_JIT": "1"}
    plain = subprocess.run(
        [sys.executable, "-c", code], cwd=ROOT, env=env, capture_output=True, text=True, timeout=60
    )
    assert plain.returncode == 0, plain.stderr
    rows = LineRows(
        np.array([[0.5, -1.0, 2.0, 1e300, 0.1, -3.1, 0.004]]),
        np.array([[300, 2**33, -40]]),
        np.array([[[1e-4, -2e-6], [2e-6, np.nan]]]),
    )
    compiled = LinesPacker("s").pack_fields(rows, 70000, 1.5, 1.25, 65535)
    assert bytes.fromhex(plain.stdout) == compiled
    scan = make_test_scan(stamp=1.5, scan_time=1.25, scan_counter=65535)
    assert compiled == reference(rows, scan, "s", 70000)


def test_the_packer_keeps_the_gil() -> None:
    from service import lines_packer

    # a call of some 30 us: giving the GIL up would make its thread wait for it after (jit)
    assert lines_packer._write.targetoptions["nogil"] is False
