"""``scanseg bench pipeline`` over the real chain: scanseg fakesensor (TCP, 50 Hz, 541 beams) ->
scanseg serve (a subprocess) -> a zenoh subscriber. Sane values only; no speed is asserted."""

from __future__ import annotations

import json
import math
import subprocess
import sys
import tempfile
import threading
import time

import pytest

from harness.bench.floor import FloorSample, paired_overhead_ms
from harness.bench.pipeline import (
    Received,
    _wait_first_lines,
    loss,
    rss_growth_mb_per_h,
    summarize,
    summary_table,
)
from harness.procs import SERVE_READY_MARK
from scanseg.errors import ScansegError


def bench_pipeline_json(*flags: str) -> dict:
    """``scanseg bench pipeline FLAGS --json`` in a subprocess -> its JSON object."""
    proc = subprocess.run(
        [sys.executable, "-m", "service.cli.main", "bench", "pipeline", *flags, "--json"],
        stdin=subprocess.DEVNULL,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout)


def test_bench_pipeline_json_over_the_fake_sensor():
    r = bench_pipeline_json("--duration", "3")
    assert r["kind"] == "pipeline" and r["beams"] == 541 and r["frequency_hz"] == 50.0
    assert 2.5 < r["duration_s"] < 10
    assert r["lines_msgs"] > 0 and r["lines_per_s"] > 0 and r["lines_per_scan"] > 0
    lat = r["latency_ms"]
    assert 0 < lat["p50"] <= lat["p90"] <= lat["p99"] <= lat["max"] < 10_000
    for key in ("lost_scans", "seq_gaps", "scan_counter_gaps", "counter_restarts", "decode_errors"):
        assert isinstance(r[key], int) and r[key] >= 0, key
    assert r["decode_errors"] == 0
    assert 0 < r["daemon_cpu_pct"] < 400
    rss = r["daemon_rss_mb"]
    assert 10 < rss["first"] <= rss["max"] and rss["last"] <= rss["max"] < 4096
    assert r["daemon"]["scans_in"] >= r["lines_msgs"] and r["daemon"]["reconnects"] >= 0
    assert math.isfinite(r["stop_s"]) and r["stop_s"] < 5
    assert 0 < r["ready_s"] < 120  # serve's own log line said its kernels were ready
    assert isinstance(r["daemon_warnings"], list)
    assert r["sensors"] == 1 and r["reordered"] == 0 and r["lines_bytes"] > 100
    # the floor, beside the chain over its window, with the payload sizes of its first second
    fl = r["floor"]
    assert fl["when"] == "beside" and abs(fl["duration_s"] - r["duration_s"]) < 0.5
    assert fl["lines_bytes"] > 100 and fl["scan_bytes"] > 2000  # 541 float32 ranges and more
    assert fl["messages"] > 0 and fl["lost"] >= 0 and 0 <= fl["publisher_cpu_pct"] < 400
    b = fl["latency_ms"]
    assert 0 < b["p50"] <= b["p90"] <= b["p99"] <= b["max"] < 10_000
    o = r["overhead_ms"]
    assert o["p99"] == lat["p99"] - b["p99"] and o["segment_p50"] > 0
    assert o["p99_less_segment"] == o["p99"] - o["segment_p50"]
    assert r["daemon_cpu_pct_less_segment"] < r["daemon_cpu_pct"]
    pr = r["paired_overhead_ms"]
    assert 0 < pr["n"] <= r["lines_msgs"] and pr["p50"] <= pr["p99"] <= pr["max"]
    assert set(r["daemon"]["stages_ms"]) == {
        "receive",
        "decode",
        "handoff",
        "segment",
        "encode",
        "put",
    }


def test_bench_pipeline_runs_several_times_and_gives_medians():
    out = bench_pipeline_json("--runs", "2", "--duration", "1", "--floor", "none")
    assert out["kind"] == "pipeline runs" and len(out["runs"]) == 2
    runs, s = out["runs"], out["summary"]
    assert s["runs"] == 2 and s["lines_msgs"] == sum(r["lines_msgs"] for r in runs) > 0
    assert s["lost_scans"] == sum(r["lost_scans"] for r in runs)
    assert len(s["load_average_1m"]) == 2 and all(x >= 0 for x in s["load_average_1m"])
    for r in runs:  # each run whole, with its own start time and the load as it began
        assert r["kind"] == "pipeline" and r["lines_msgs"] > 0 and len(r["load_average"]) == 3
        assert r["started_utc"].endswith("Z")
    cpu = s["figures"]["daemon CPU per sensor"]
    got = sorted(r["daemon_cpu_pct_per_sensor"] for r in runs)
    assert (cpu["min"], cpu["max"], cpu["n"]) == (got[0], got[1], 2)
    assert cpu["median"] == pytest.approx(sum(got) / 2)
    assert "floor p50" not in s["figures"]  # no floor measured: no floor figure, no overhead
    assert "over p50 less segmentation" not in s["figures"]


def test_the_summary_of_runs_skips_what_a_run_lacks():
    def run(over: float | None, cpu: float, lost: int) -> dict:
        r = {"lines_msgs": 100, "lost_scans": lost, "reordered": 0, "load_average": [0.5, 0, 0]}
        r["daemon_cpu_pct_per_sensor"] = cpu
        if over is not None:
            r["overhead_ms"] = {"p50_less_segment": over, "p99_less_segment": math.nan}
        return r

    s = summarize([run(0.2, 5.0, 0), run(None, 6.0, 1), run(0.5, 4.0, 0)])
    assert s["runs"] == 3 and s["lines_msgs"] == 300 and s["lost_scans"] == 1
    f = s["figures"]
    over = f["over p50 less segmentation"]
    assert over["median"] == pytest.approx(0.35) and (over["min"], over["max"]) == (0.2, 0.5)
    assert (over["n"], over["unit"]) == (2, "ms")  # the run without a floor is left out
    assert "over p99 less segmentation" not in f  # NaN in every run: nothing to summarise
    assert (f["daemon CPU per sensor"]["median"], f["daemon CPU per sensor"]["n"]) == (5.0, 3)
    text = summary_table(s)
    assert "over 3 runs (load average as each began: 0.50, 0.50, 0.50)" in text
    assert "over p50 less segmentation   +0.35 ms (+0.20 to +0.50) in 2 runs" in text
    assert "daemon CPU per sensor        5.00 % (4.00 to 6.00)\n" in text
    assert "lost / reordered scans       1 / 0 of 300 lines messages" in text
    assert [(g["goal"], g["met"]) for g in s["goals"]] == [
        ("over p50 less segmentation <= 0.3 ms", False),
        ("daemon CPU per sensor <= 5 %", True),
        ("no scan lost or reordered", False),
    ]
    assert "  daemon CPU per sensor <= 5 %             met (5.000)" in text
    assert "  no scan lost or reordered                not met (1)" in text


def test_bench_pipeline_refuses_a_bad_number_of_runs():
    proc = subprocess.run(
        [sys.executable, "-m", "service.cli.main", "bench", "pipeline", "--runs", "0"],
        stdin=subprocess.DEVNULL,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2 and "--runs must be 1..100" in proc.stderr


def test_bench_pipeline_lines_only_takes_counters_from_the_lines():
    """``--subscribe lines``: no scan message is taken (the daemon sends none, the floor none),
    and the device counters still come, from the lines messages."""
    r = bench_pipeline_json("--duration", "2", "--subscribe", "lines")
    assert r["subscribe"] == "lines" and r["lines_msgs"] > 0
    assert r["scan_bytes"] == 0 and r["floor"]["scan_bytes"] == 0
    assert r["floor"]["messages"] > 0 and r["decode_errors"] == 0
    assert r["lost_scans"] == 0 and r["scan_counter_gaps"] == 0 and r["counter_restarts"] == 0


def test_the_collector_reads_the_device_counter_off_lines_messages():
    from types import SimpleNamespace

    from harness.bench.pipeline import Collector
    from service import schema
    from tests.service.helpers import make_test_scan

    c = Collector()
    for seq, counter in ((5, 65534), (6, 65535), (7, 1)):  # the device lost one scan at the wrap
        payload = schema.LinesMsg.pack([], make_test_scan(scan_counter=counter), "b", seq, seq)
        c.on_lines(SimpleNamespace(payload=SimpleNamespace(to_bytes=lambda p=payload: p)))
    c.drain()
    assert c.counters == {5: 65534, 6: 65535, 7: 1}
    assert loss(c.lines, c.counters) == (1, 0, 1, 0)


def test_paired_overhead_pairs_each_message_with_the_nearest_floor_payload():
    floor = [FloorSample(recv=t + 0.0005, sent=t, seq=i) for i, t in enumerate((1.0, 1.02, 1.04))]
    # chain messages 3 ms after a floor payload (2.5 and 4.5 ms on their way, the floor's 0.5 ms);
    # the last has no floor payload within 10 ms
    chain = [(1.003, 1.003 + 0.0025), (1.023, 1.023 + 0.0045), (1.2, 1.21)]
    p = paired_overhead_ms(chain, floor, 0.01)
    assert p["n"] == 2 and abs(p["max"] - 4.0) < 1e-9 and abs(p["p50"] - 3.0) < 1e-9
    assert paired_overhead_ms([], floor)["n"] == 0


def rx(seq: int) -> Received:
    return Received(recv=1.0, stamp=1.0, scan_seq=seq, n_lines=3)


def test_loss_counts_both_kinds_of_gap():
    # scan 3 was dropped in the daemon; between seq 5 and 6 the device counter jumped by 3
    lines = [rx(s) for s in (1, 2, 4, 5, 6)]
    counters = {1: 65533, 2: 65534, 3: 65535, 4: 0, 5: 1, 6: 4}  # 16-bit wrap at 4
    lost, seq_gaps, counter_gaps, restarts = loss(lines, counters)
    assert (seq_gaps, counter_gaps, restarts) == (1, 2, 0)
    assert lost == 3  # counters 65533..4 span 8 scans, 5 lines arrived
    assert loss([], {}) == (0, 0, 0, 0)
    assert loss([rx(s) for s in range(10)], {s: s + 100 for s in range(10)}) == (0, 0, 0, 0)


def test_a_counter_restart_is_not_a_loss():
    # the device restarted its measurement after a reconnect: counters start again at 0
    lines = [rx(s) for s in range(6)]
    counters = {0: 500, 1: 501, 2: 502, 3: 0, 4: 1, 5: 2}
    assert loss(lines, counters) == (0, 0, 0, 1)
    counters[3] = 502  # the same counter twice is a restart too
    assert loss(lines, counters) == (0, 0, 0, 2)
    # a restart from above 32768 is a numeric drop too, not a forward step of 24288 scans
    counters = {0: 41246, 1: 41247, 2: 41248, 3: 0, 4: 1, 5: 2}
    assert loss(lines, counters) == (0, 0, 0, 1)


def test_rss_growth_is_the_slope_of_the_second_half():
    mb = 2**20
    warm_then_flat = [50 * mb + i * mb for i in range(30)] + [80 * mb] * 30
    assert abs(rss_growth_mb_per_h(warm_then_flat)) < 1e-6
    leak = [80 * mb + i * 1024 for i in range(60)]  # 1 kB a second
    assert abs(rss_growth_mb_per_h(leak) - 3600 / 1024) < 1e-6
    assert rss_growth_mb_per_h([mb] * 5) is None


def test_several_fake_sensors_are_put_in_or_out_of_phase():
    import argparse

    from harness.bench.pipeline import _mirrors

    args = argparse.Namespace(frequency=25.0, phases="spread", duration=20.0)
    assert _mirrors(3, args) == [(0.0, 0.0), (40.0 / 3, 0.0), (80.0 / 3, 0.0)]
    assert _mirrors(1, args) is None  # one sensor keeps its own
    args.phases = "aligned"
    assert _mirrors(3, args) == [(0.0, 0.0)] * 3
    args.phases = "sweep"  # 2000 ppm of 20 s: sensor 1 one period (40 ms) behind at the end
    assert _mirrors(3, args) == [(0.0, 0.0), (0.0, 2000.0), (0.0, 4000.0)]


def test_the_floor_streams_keep_the_sensors_phases():
    """A real floor publisher process, two keys at 25 Hz: with ``mirrors`` the second key's
    payloads go 20 ms after the first's; each key counts its own sequence."""
    import statistics
    import time

    from harness.bench.floor import Floor

    floor = Floor(["t/f0", "t/f1"], 64, 256, frequency=25.0, mirrors=[(0.0, 0.0), (20.0, 0.0)])
    try:
        floor.start(3.0)
        floor.open_window()
        time.sleep(1.0)
        floor.close_window()
        time.sleep(0.2)
    finally:
        floor.stop()
    first, second = ({x.seq: x.sent for x in floor._got[k]} for k in floor.keys)
    gaps = [second[s] - first[s] for s in first if s in second]
    assert len(gaps) >= 15
    assert abs(statistics.median(gaps) - 0.020) < 0.005
    assert floor.result()["lost"] == 0


class _NoLines:
    first = threading.Event()  # never set: no lines message comes


def test_the_first_lines_are_awaited_from_the_end_of_serves_compile() -> None:
    """A serve that takes 1 s to compile and then sends nothing: the 0.3 s for the first lines
    start at its ready line."""
    script = (
        f"import sys, time; time.sleep(1.0); sys.stderr.write('{SERVE_READY_MARK.decode()}\\n');"
        " sys.stderr.flush(); time.sleep(30)"
    )
    with tempfile.TemporaryFile() as err:
        t0 = time.monotonic()
        child = subprocess.Popen([sys.executable, "-c", script], stderr=err)
        try:
            with pytest.raises(ScansegError, match=r"within 0\.3 s of its kernels being ready"):
                _wait_first_lines(child, err, [_NoLines()], 0.3, t0)
            assert time.monotonic() - t0 >= 1.3
        finally:
            child.kill()
            child.wait()
