"""``harness.procs``: waiting for a serve child's kernels, with real child processes."""

from __future__ import annotations

import subprocess
import sys
import tempfile
import time
from typing import IO

import pytest

from harness.procs import SERVE_READY_MARK, serve_ready, stderr_tail, wait_serve_ready
from scanseg.errors import ScansegError


def _child(script: str, err: IO[bytes]) -> subprocess.Popen[bytes]:
    return subprocess.Popen([sys.executable, "-c", script], stderr=err, stdout=subprocess.DEVNULL)


def test_the_wait_ends_at_the_ready_line_and_leaves_where_the_child_writes() -> None:
    mark = SERVE_READY_MARK.decode()
    script = (
        "import sys, time; sys.stderr.write('compiling\\n'); sys.stderr.flush(); time.sleep(0.8);"
        f" sys.stderr.write('{mark} in 0.80 s\\n'); sys.stderr.flush(); time.sleep(0.3);"
        " sys.stderr.write('asked for scans\\n'); sys.stderr.flush(); time.sleep(30)"
    )
    with tempfile.TemporaryFile() as err:
        t0 = time.monotonic()
        child = _child(script, err)
        try:
            assert not serve_ready(err)
            waited = wait_serve_ready(child, err, t0, "test")
            assert 0.8 <= waited < 30 and serve_ready(err)
            time.sleep(0.6)
        finally:
            child.kill()
            child.wait()
        lines = stderr_tail(err).split(" | ")
    assert lines == ["compiling", f"{mark} in 0.80 s", "asked for scans"]


def test_a_child_that_exits_before_it_is_ready_is_reported_at_once() -> None:
    with tempfile.TemporaryFile() as err:
        t0 = time.monotonic()
        child = _child("import sys; sys.stderr.write('no numba here\\n'); sys.exit(3)", err)
        with pytest.raises(ScansegError, match="status 3: no numba here"):
            wait_serve_ready(child, err, t0, "test")
        assert time.monotonic() - t0 < 30


def test_a_compile_past_the_cap_is_an_error_and_says_so_on_stderr(
    capsys: pytest.CaptureFixture[str],
) -> None:
    with tempfile.TemporaryFile() as err:
        child = _child("import time; time.sleep(30)", err)
        try:
            started = time.monotonic() - 6.0  # spawned "6 s ago": past the notice
            with pytest.raises(ScansegError, match=r"within 6\.5 s: \(nothing on stderr\)"):
                wait_serve_ready(child, err, started, "bench test", cap_s=6.5)
        finally:
            child.kill()
            child.wait()
    assert "bench test: scanseg serve is compiling its kernels" in capsys.readouterr().err
