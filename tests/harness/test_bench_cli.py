"""``scanseg bench pipeline`` runs end to end and reports its numbers (no speed asserted)."""

from __future__ import annotations

import json
import subprocess
import sys


def test_bench_pipeline_json_on_a_synthetic_sensor():
    proc = subprocess.run(
        [sys.executable, "-m", "service.cli.main", "bench", "pipeline", "--json",
         "--sensor", "synthetic://office?rate=50&cache=8", "--step", "1", "--duration", "1.5"],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    r = json.loads(proc.stdout)
    assert r["lines_msgs"] > 0 and r["seq_gaps"] >= 0
    assert r["latency_ms"]["p50"] > 0 and r["latency_ms"]["p99"] >= r["latency_ms"]["p50"]
    assert r["daemon_cpu_pct"] > 0 and r["daemon_rss_mb"]["max"] > 0
    assert r["daemon"]["scans_in"] >= r["lines_msgs"] and r["stop_s"] < 5
