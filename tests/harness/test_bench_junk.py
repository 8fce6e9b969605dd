"""``scanseg bench junk``: serve's status while a "sensor" answers only junk (real TCP, a real
serve subprocess); the counters, not any timing, are asserted."""

from __future__ import annotations

import json
import subprocess
import sys


def _run(*extra: str, duration: float = 3.0) -> list[dict]:
    argv = [sys.executable, "-m", "service.cli.main", "bench", "junk", "--duration", str(duration)]
    proc = subprocess.run(
        [*argv, "--json", *extra],
        stdin=subprocess.DEVNULL,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 0, proc.stderr
    return [json.loads(line) for line in proc.stdout.splitlines()]


def test_junk_is_counted_in_the_status_as_it_comes():
    # the probes of both dialects time out after ~3.9 s (measured): the error shows after that
    rows = _run("--megabytes", "12", "--rate", "2", duration=7.0)
    assert len(rows) >= 2
    garbage = [r["garbage_bytes"] for r in rows]
    assert garbage == sorted(garbage) and garbage[0] > 0  # growing while it comes
    assert all(r["timeouts"] == 0 and r["unframed_bytes"] == 0 for r in rows)
    assert rows[-1]["corrupt_telegrams"] >= garbage[-1] // 65536
    assert any("bytes that form no telegram" in (r["error"] or "") for r in rows)


def test_a_frame_that_never_ends_is_dropped_at_its_bound_and_counted():
    rows = _run("--megabytes", "1", "--never-ending")
    last = rows[-1]  # the counters only grow; the first status may come before the junk
    assert last["garbage_bytes"] >= 65536 and last["corrupt_telegrams"] >= 1
