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


def _children(pid: int) -> set[int]:
    """The pids whose parent is ``pid`` (from /proc)."""
    import os

    out = set()
    for name in os.listdir("/proc"):
        if name.isdigit():
            try:
                with open(f"/proc/{name}/stat") as f:
                    fields = f.read().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == pid and fields[0] != "Z":
                out.add(int(name))
    return out


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def test_sigterm_stops_the_bench_and_every_process_it_started():
    import signal
    import time

    proc = subprocess.Popen(
        [sys.executable, "-m", "service.cli.main", "bench", "pipeline", "--duration", "60"],
        stdin=subprocess.DEVNULL,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )
    try:
        deadline = time.monotonic() + 60
        kids: set[int] = set()
        while len(kids) < 2 and time.monotonic() < deadline:  # the fake sensor and serve
            time.sleep(0.2)
            kids = _children(proc.pid)
        assert len(kids) >= 2
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(30) == 130
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    time.sleep(0.5)
    assert not [k for k in kids if _alive(k)]
