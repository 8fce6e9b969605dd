"""Soak (issue 5): fake sensor 50 Hz -> ``scanseg serve`` -> subscriber, each its own process
(``scanseg bench soak``): no loss the daemon did not count, no growth in threads, file
descriptors or memory. 15 s in the suite; the 60 s CI soak is marked slow (600 s is the
benchmark)."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest


def soak(duration: float, interval: float) -> dict:
    proc = subprocess.run(
        [sys.executable, "-m", "service.cli.main", "bench", "soak", "--duration", f"{duration:g}",
         "--interval", f"{interval:g}", "--json"],
        capture_output=True, text=True, timeout=duration + 120,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout)


def check(r: dict, duration: float) -> None:
    assert r["kind"] == "soak" and r["duration_s"] >= duration - 1
    assert r["lines_msgs"] >= 0.8 * duration * 50, r
    daemon = r["daemon"]
    assert daemon is not None and daemon["reconnects"] == 0, r
    counted = sum(daemon["drops"].values())
    # every scan lost was dropped by the daemon and counted (a loaded machine may make the
    # worker skip a scan; the acquisition never does): nothing vanished unnoticed
    assert r["lost_scans"] <= counted + 2 and r["seq_gaps"] <= counted + 2, r
    assert r["scan_counter_gaps"] == 0, r  # the driver missed no scan of the device
    # no growth
    assert r["threads"]["last"] <= r["threads"]["first"], r
    assert r["fds"]["last"] <= r["fds"]["first"], r
    assert r["rss_mb"]["growth_after_first_interval"] < 8.0, r


def test_soak_15_s():
    check(soak(15, 5), 15)


@pytest.mark.slow
def test_soak_60_s():
    r = soak(60, 10)
    check(r, 60)
    # the daemon's 1-slot latest-wins mailbox drops a scan whenever its worker is scheduled a
    # period late; on a quiet machine that is never, on a loaded 2-core CI box a few per minute
    # (counted, checked above). ``bench soak`` reports ok only with no loss at all.
    assert r["lost_scans"] <= 0.01 * 60 * 50, r
    assert r["rss_mb"]["slope_mb_per_min"] < 2.0, r
