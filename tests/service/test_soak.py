"""The CI-sized soak of issue 5: 60 s at 50 Hz through fake sensor -> serve -> subscriber, no
loss and no growth in threads, file descriptors or memory (``scanseg bench soak``)."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest


@pytest.mark.slow
def test_soak_60_s():
    proc = subprocess.run(
        [sys.executable, "-m", "service.cli.main", "bench", "soak", "--duration", "60", "--json"],
        capture_output=True, text=True, timeout=180,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    r = json.loads(proc.stdout)
    assert r["lines_msgs"] >= 0.95 * 60 * 50
    assert r["lost_scans"] == 0 and r["seq_gaps"] == 0, r
    assert r["threads"]["last"] <= r["threads"]["first"] and r["fds"]["last"] <= r["fds"]["first"]
    assert r["rss_mb"]["growth_after_first_interval"] < 8.0, r
    assert r["ok"], r
