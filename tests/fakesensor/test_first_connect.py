"""Known clients stream on their FIRST connect to a fake sensor started 0.2 s before, with the
defaults (a device that has been on): the start-up orders and timeouts of cola-lms1xx.md 6.1-6.4
replayed as raw-socket scripts (tests/fakesensor/clients.py)."""

from __future__ import annotations

import itertools
import re
import subprocess
import sys
import time
from collections.abc import Callable

import pytest

from tests.fakesensor import clients
from tests.fakesensor.conftest import RawClient

#: (client, dialect the client expects the device in, script)
CLIENTS: dict[str, tuple[str, Callable[[int], list]]] = {
    "clearpath-ros1": ("a", lambda port: clients.run_clearpath(port, ros=1, scans=25)),
    "clearpath-ros2": ("a", lambda port: clients.run_clearpath(port, ros=2, scans=25)),
    "sick_scan_xd-colab": ("b", lambda port: clients.run_sick_scan_xd(port, scans=25)),
    "sick_scan_xd-colaa": (
        "a",
        lambda port: clients.run_sick_scan_xd(port, binary=False, scans=25),
    ),
    "sicktoolbox": ("a", lambda port: clients.run_sicktoolbox(port, scans=25)),
}
#: fresh starts per client in the slow test (the normal suite runs one each)
FRESH_STARTS = 20


def _first_connect(factory, name: str) -> list:
    dialect, script = CLIENTS[name]
    fs = factory(dialect=dialect)
    time.sleep(0.2)  # the client starts 0.2 s after the sensor
    scans = script(fs.port)
    fs.close()
    return scans


@pytest.mark.parametrize("name", list(CLIENTS))
def test_streams_on_first_connect(fake_lms_factory, name):
    scans = _first_connect(fake_lms_factory, name)
    counters = [t.args[0].scan_counter for t in scans]
    assert counters == list(range(counters[0], counters[0] + len(scans)))  # none lost
    gaps = {
        b.args[0].time_since_startup_us - a.args[0].time_since_startup_us
        for a, b in itertools.pairwise(scans)
    }
    assert gaps == {20000}


def test_clients_restarted_on_a_stopped_device_stream_on_their_first_connect(fake_lms_factory):
    """A previous client left the device stopped (sick_scan_xd's exit: SetAccessMode,
    LMCstopmeas); LMCstartmeas measures again at once, so the next start streams."""
    fs = fake_lms_factory()
    for run in (
        lambda: clients.run_clearpath(fs.port, ros=1, scans=10),
        lambda: clients.run_clearpath(fs.port, ros=2, scans=10),
        lambda: clients.run_sicktoolbox(fs.port, scans=10),
    ):
        with RawClient(fs.port) as c:
            c.one_read(clients.stx("sMN SetAccessMode 03 F4724744"))
            assert c.one_read(clients.stx("sMN LMCstopmeas")) == clients.stx("sAN LMCstopmeas 0")
        assert fs.device.phase == "stopped"
        assert len(run()) == 10


def test_clearpath_gives_up_on_a_late_first_scan(fake_lms_factory):
    """The scripts do notice what the clients notice: 120 ms to the first scan is too late."""
    fs = fake_lms_factory(faults=["late-first-scan:seconds=0.12"])
    with pytest.raises(clients.NotStreaming, match="timed out on delivering scan 1"):
        clients.run_clearpath(fs.port, ros=2, scans=3)


def test_clearpath_ros1_sees_a_power_on(fake_lms_factory):
    fs = fake_lms_factory(warmup=5.0)  # a device just switched on: still booting
    with pytest.raises(clients.NotStreaming, match=r"STlms .*not 7"):
        clients.run_clearpath(fs.port, ros=1, scans=3)


def _first_connect_cli(name: str) -> list:
    """The same against ``scanseg fakesensor`` with its default flags, as a user starts it."""
    dialect, script = CLIENTS[name]
    cmd = [sys.executable, "-m", "service.cli.main", "fakesensor", "--port", "0"]
    proc = subprocess.Popen(
        [*cmd, "--dialect", dialect], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True
    )
    try:
        line = proc.stdout.readline()  # printed once it listens
        m = re.search(r"port\(s\) (\d+)", line)
        assert m, line
        time.sleep(0.2)
        return script(int(m.group(1)))
    finally:
        proc.terminate()
        proc.wait(timeout=10)


@pytest.mark.slow
@pytest.mark.timeout(600)
@pytest.mark.parametrize("name", list(CLIENTS))
def test_streams_on_first_connect_twenty_fresh_starts(name):
    failures = []
    for _ in range(FRESH_STARTS):
        try:
            _first_connect_cli(name)
        except clients.NotStreaming as exc:
            failures.append(str(exc))
    print(f"{name}: {len(failures)} of {FRESH_STARTS} fresh starts did not stream: {failures}")
    assert not failures
