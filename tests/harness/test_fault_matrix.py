"""The fault matrix of issue 5 in the suite: the serve pipeline (exactly what ``scanseg serve``
builds) against the fake LMS100 over loopback TCP with one fault at a time, a zenoh subscriber
counting lines and device scan counters. For each fault the daemon survives, recovers, says what
happened in its status (reconnects, corrupt counters, state) and loses only the scans of the
outage, counted by the device's scan counters. ``scanseg bench soak --faults`` prints the matrix.

tests/service/test_faults.py runs disconnect, garbage, stall and restart; this file the others
(and the driver states behind each), plus ``scanseg serve`` itself as a process against
``scanseg fakesensor --fault``, watched only through zenoh.
"""

from __future__ import annotations

import json
import re
import subprocess
import sys
import threading
import time

import msgpack
import pytest
import zenoh

from harness.faultmatrix import FAULTS, FaultResult, counter_loss, run_fault
from harness.procs import spawn_scanseg, stop_process
from harness.soak import fault_matrix, loss_bounded
from service.zenoh_config import ZenohSettings, open_session
from tests.service.conftest import free_port


def check_common(r: FaultResult) -> None:
    assert r.error is None or r.state == "streaming", r
    assert r.state == "streaming" and r.recovered, r
    assert r.spec is None or r.fired >= 1, r
    assert loss_bounded(r), r
    assert r.states and r.states[-1][0] == "streaming", r.story()


def test_counter_loss_rules():
    p = 1 / 50
    assert counter_loss([(0.0, 10), (p, 11), (2 * p, 12)]) == (0, 0)
    assert counter_loss([(0.0, 65535), (p, 0), (4 * p, 3)]) == (2, 0)  # wraps
    # the device restarted (counter back to 0) after 10 periods: 9 lost, by time
    assert counter_loss([(0.0, 500), (10 * p, 0)]) == (9, 1)


@pytest.mark.parametrize("name", ["corrupt-checksum-b", "corrupt-frame-a"])
def test_corrupt_scans_cost_only_themselves(name):
    r = run_fault(name, 2.0)
    check_common(r)
    assert r.corrupt_telegrams >= 1, r
    # a damaged scan is skipped, the stream goes on: the counters show at most the damaged ones
    # (plus what the daemon dropped and counted)
    assert r.counter_lost <= r.corrupt_telegrams + r.mailbox_drops + 3, r


def test_refused_connections_back_off_until_the_ports_return():
    r = run_fault("refuse-2s", 2.0)
    check_common(r)
    assert r.startup_s >= 1.5, r  # the ports refused for 2 s from the start
    assert r.reconnects >= 1, r
    startup = dict(r.startup_states)
    assert startup.get("backoff", 0.0) > 0.5, r.startup_story()  # it waited, it did not spin
    # bounded backoff: the first lines came soon after the ports returned (backoff max 5 s)
    assert r.startup_s < 2.0 + 5.0 + 2.0, r


def test_sfa_at_start_up_is_retried():
    r = run_fault("sfa-startup", 2.0)
    check_common(r)
    assert r.reconnects >= 1 or (r.source_stats or {}).get("sopas_errors", 0) >= 1, r
    assert r.counter_lost <= r.mailbox_drops + 3, r  # after start-up nothing is lost


def test_slow_writes_lose_nothing_but_counted_drops():
    # 150 kB/s carries a 2.4 kB CoLa-A scan in 16 ms of its 20: on a loaded host the sensor's
    # writer falls behind now and then and drops a scan (counted by the sensor, and seen by the
    # daemon as a counter gap); nothing else may go missing
    r = run_fault("slow-write", 2.0)
    check_common(r)
    bound = max(r.outage_scans, r.corrupt_telegrams) + r.mailbox_drops + r.sensor_dropped + 3
    assert r.counter_lost <= bound, r
    assert r.driver_lost_scans >= r.sensor_dropped - 3, r  # the daemon counted them


def test_dialect_change_is_followed():
    r = run_fault("dialect-change", 3.0)
    check_common(r)


def test_fault_matrix_prints_every_row(capsys):
    import io

    buf = io.StringIO()
    rows = fault_matrix(["none"], 1.0, out=buf)
    text = buf.getvalue()
    assert len(rows) == 1 and rows[0].fault == "none"
    header, row = text.splitlines()[:2]
    assert "what the driver did" in header and row.startswith("none")
    assert "yes" in row and "stream" in row
    issue_5 = {"disconnect", "stall-3s", "garbage", "corrupt-checksum-b", "slow-write",
               "refuse-2s", "sfa-startup", "dialect-change", "restart"}  # fmt: skip
    assert set(FAULTS) >= issue_5


def _spawn(argv: list[str]) -> subprocess.Popen[str]:
    return spawn_scanseg(argv, text=True)


def _stop(p: subprocess.Popen[str]) -> str:
    stop_process(p)
    return p.stderr.read() if p.stderr else ""


def test_scanseg_serve_process_survives_repeated_disconnects():
    """The real daemon process: every 40 scans the fake sensor drops the connection; subscribers
    see the reconnects in the status and the lines keep coming; the daemon keeps running."""
    fake = _spawn(
        ["fakesensor", "--port", "0", "--warmup", "0.05", "--spinup", "0.05",
         "--fault", "disconnect:after=40,every=40"]
    )  # fmt: skip
    serve = None
    session = None
    try:
        m = re.search(r"port\(s\) (\d+)", fake.stdout.readline())
        assert m, _stop(fake)
        ep = f"tcp/127.0.0.1:{free_port()}"
        serve = _spawn(["serve", "--sensor", f"tcp://127.0.0.1:{m.group(1)}", "--listen", ep,
                        "--name", "fx"])  # fmt: skip
        lock = threading.Lock()
        lines: list[float] = []
        statuses: list[dict] = []

        def on_lines(_s: zenoh.Sample) -> None:
            with lock:
                lines.append(time.monotonic())

        def on_status(s: zenoh.Sample) -> None:
            with lock:
                statuses.append(msgpack.unpackb(s.payload.to_bytes(), raw=False))

        session = open_session(ZenohSettings(connect=(ep,)), "echo")
        session.declare_subscriber("scanseg/fx/lines", zenoh.handlers.Callback(on_lines))
        session.declare_subscriber("scanseg/fx/status", zenoh.handlers.Callback(on_status))
        deadline = time.monotonic() + 40
        while time.monotonic() < deadline:
            with lock:
                done = any(s.get("reconnects", 0) >= 3 for s in statuses)
            if done or serve.poll() is not None:
                break
            time.sleep(0.2)
        assert serve.poll() is None, _stop(serve)
        with lock:
            last = statuses[-1]
            n0 = len(lines)
        assert last["reconnects"] >= 3, last
        assert last["state"] in ("streaming", "backoff", "connecting", "configuring",
                                 "waiting_ready"), last  # fmt: skip
        # scanseg echo, as a user would watch it, shows the reconnects in the status
        echo = subprocess.run(
            [sys.executable, "-m", "service.cli.main", "echo", "--connect", ep,
             "--key", "scanseg/fx/status", "--format", "jsonl", "--count", "2",
             "--duration", "20", "--interval", "0"],
            capture_output=True, text=True, timeout=60,
        )  # fmt: skip
        assert echo.returncode == 0, echo.stderr
        rows = [json.loads(x) for x in echo.stdout.splitlines() if x.strip()]
        assert rows and all(r.get("reconnects", 0) >= 3 for r in rows), rows
        with lock:
            assert len(lines) > n0  # still delivering after the reconnects
    finally:
        if session is not None:
            session.close()
        if serve is not None:
            _stop(serve)
        _stop(fake)
