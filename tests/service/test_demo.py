"""``scanseg demo`` end to end without a terminal, and the terminal renderer of service.view on a
known scan at a fixed terminal size."""

from __future__ import annotations

import logging
import math
import re
import signal
import subprocess
import sys

import numpy as np
import pytest

from scanseg.errors import ConfigError
from service import schema, view
from service.cli.demo import LogTap, scan_config

ANSI = re.compile(r"\x1b\[[0-9;?]*[A-Za-z]")
PLAIN = re.compile(
    r"^t=(?P<t>[\d.]+)s scans=(?P<scans>\d+) \((?P<rate>[\d.]+)/s\) lines/scan=(?P<lps>[\d.]+|-) "
    r"latency p50=(?P<p50>[\d.]+ms|-) p99=(?P<p99>[\d.]+ms|-) drops=(?P<drops>\d+)$"
)


def wall_scan(x_m: float = 2.0, half_width_m: float = 2.0) -> schema.ScanMsg:
    """541 beams over 270 deg; a wall at x = ``x_m`` for |y| <= ``half_width_m``, else no echo."""
    n = 541
    angle_min, inc = -math.radians(135.0), math.radians(0.5)
    a = angle_min + inc * np.arange(n)
    with np.errstate(divide="ignore", invalid="ignore"):
        r = x_m / np.cos(a)
    y = r * np.sin(a)
    ok = (np.cos(a) > 0) & (np.abs(y) <= half_width_m)
    ranges = np.where(ok, r, np.nan).astype(np.float32)
    return schema.ScanMsg(
        sensor="t",
        seq=7,
        stamp=1000.0,
        scan_time=999.98,
        time_increment=1e-5,
        scan_period=0.02,
        device_time_us=0,
        scan_counter=7,
        angle_min=angle_min,
        angle_increment=inc,
        range_max=20.0,
        ranges=ranges,
    )


def wall_lines(x_m: float = 2.0, half_width_m: float = 2.0, scan_seq: int = 7) -> schema.LinesMsg:
    line = schema.LineMsg(
        start=(x_m, -half_width_m),
        end=(x_m, half_width_m),
        rho=x_m,
        alpha=0.0,
        covariance=((1e-6, 0.0), (0.0, 1e-6)),
        n_inliers=90,
        rms=0.01,
        first_beam=180,
        last_beam=360,
    )
    return schema.LinesMsg(
        sensor="t", seq=scan_seq, stamp=1000.0, scan_seq=scan_seq, scan_time=999.98, lines=(line,)
    )


def test_frame_of_a_known_scan_has_the_wall_in_the_right_cells():
    cols, rows = 81, 24
    frame = view.render_frame(
        wall_scan(),
        wall_lines(),
        cols=cols,
        rows=rows,
        title="scanseg demo",
        status="scans 1 (50.0/s)",
        extent_m=4.0,
        color=False,
    )
    lines = [line.removesuffix("\x1b[K") for line in frame.split("\r\n")]
    assert len(lines) == rows
    assert all(len(line) <= cols - 1 for line in lines)  # never the last column: no auto-wrap
    assert lines[0] == "scanseg demo"
    assert lines[-2] == "scans 1 (50.0/s)"
    assert lines[-1].startswith("view +-4 m")
    plot = lines[1:-2]
    assert len(plot) == rows - 3
    # canvas 80 x 21 cells = 160 x 84 dots, 84 / 8 m = 10.5 dots/m, sensor at dot (80, 42)
    assert plot[42 // 4][80 // 2] == "^"
    wall_row = int((42 - 2.0 * 10.5) // 4)  # x = 2 m is 21 dots above the sensor
    u_left, u_right = 80 - 2.0 * 10.5, 80 + 2.0 * 10.5  # y = +2 m is to the left
    for c in range(int(u_left // 2) + 1, int(u_right // 2)):
        assert 0x2800 < ord(plot[wall_row][c]) <= 0x28FF, (c, plot[wall_row])
    # nothing but the wall and the sensor: every other row is blank
    for r, text in enumerate(plot):
        if r not in (wall_row, 42 // 4):
            assert text.strip() == "", (r, text)


def test_colour_frame_is_the_plain_frame_plus_ansi_codes():
    kw = dict(cols=60, rows=20, title="t", status="s", extent_m=3.0)
    plain = view.render_frame(wall_scan(), wall_lines(), color=False, **kw)
    colour = view.render_frame(wall_scan(), wall_lines(), color=True, **kw)
    assert "\x1b[9" in colour  # the line palette and the grey points are bright SGR codes
    assert ANSI.sub("", colour) == ANSI.sub("", plain)


def test_frame_fits_tiny_terminals_and_handles_no_data():
    frame = view.render_frame(None, None, cols=20, rows=8, title="x" * 50, color=False)
    lines = [ANSI.sub("", line) for line in frame.split("\r\n")]
    assert len(lines) == 8 and all(len(line) <= 19 for line in lines)


def test_auto_extent_holds_the_points():
    x, y = view.scan_points(wall_scan(x_m=5.0, half_width_m=3.0))
    assert view.fit_extent(x, y) == 6.0  # the nice extent above max(|x|, |y|) = 5 m (+5 %)
    nan = np.full(3, np.nan)
    assert view.fit_extent(nan, nan) == view.NICE_EXTENTS_M[-1]


def test_view_stats_rates_latency_and_drops():
    stats = view.ViewStats(window_s=1.0, start=0.0)
    t0 = 1000.0  # the stamp of wall_lines
    for i, seq in enumerate([0, 1, 2, 4, 5]):  # scan 3 never arrived
        stats.add_lines(wall_lines(scan_seq=seq), received=t0 + 0.2 * i)
    snap = stats.snapshot(now=t0 + 1.0, mono=1.0)
    assert snap.scans == 5 and snap.drops == 1 and snap.t == 1.0
    assert snap.lines_per_scan == 1.0
    assert snap.rate_hz == pytest.approx(5.0)
    assert snap.p50_ms == pytest.approx(400.0)  # receive - stamp of the middle one
    m = PLAIN.match(snap.plain())
    assert m is not None, snap.plain()
    assert m["scans"] == "5" and m["drops"] == "1"
    half = stats.snapshot(now=t0 + 1.5)  # the window holds the arrivals at +0.6 and +0.8 s
    assert half.rate_hz == pytest.approx(2.0)
    later = stats.snapshot(now=t0 + 5.0)  # the window emptied: no rate, no latency
    assert later.rate_hz == 0.0 and math.isnan(later.p50_ms)
    assert PLAIN.match(later.plain())


def test_step_0_25_needs_25_hz():
    assert scan_config(None, 0.25) == (25.0, 0.25)
    assert scan_config(None, 0.5) == (50.0, 0.5)
    assert scan_config(25.0, 1.0) == (25.0, 0.5)
    with pytest.raises(ConfigError, match="25 Hz"):
        scan_config(50.0, 0.25)


def test_demo_rejects_bad_usage():
    proc = subprocess.run(
        [sys.executable, "-m", "service.cli.main", "demo", "--step", "0.25", "--frequency", "50"],
        stdin=subprocess.DEVNULL,
        capture_output=True,
        text=True,
        timeout=30,
    )
    assert proc.returncode == 2
    assert "25 Hz" in proc.stderr


def test_demo_without_a_terminal_prints_status_lines_and_exits_0():
    proc = subprocess.run(
        [sys.executable, "-m", "service.cli.main", "demo", "--duration", "3"],
        stdin=subprocess.DEVNULL,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 0, proc.stderr
    out = proc.stdout.splitlines()
    assert out[0].startswith("scanseg demo: fake LMS100 tcp://127.0.0.1:")
    status = [PLAIN.match(line) for line in out[1:]]
    assert status and all(status), out
    last = status[-1]
    assert int(last["scans"]) > 0, out
    assert last["lps"] != "-" and float(last["lps"]) > 0, out
    assert last["p50"] != "-", out


def test_demo_stops_on_ctrl_c_with_status_0():
    proc = subprocess.Popen(
        [sys.executable, "-m", "service.cli.main", "demo"],
        stdin=subprocess.DEVNULL,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        assert proc.stdout is not None
        header = proc.stdout.readline()
        assert header.startswith("scanseg demo: "), header
        first = proc.stdout.readline()
        assert PLAIN.match(first.strip()), first
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=15)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 0, err
    assert "Traceback" not in err


def test_log_tap_keeps_warnings_for_after_the_view():
    tap = LogTap()

    def record(msg: str, age_s: float = 0.0) -> logging.LogRecord:
        r = logging.LogRecord("x", logging.WARNING, __file__, 1, msg, None, None)
        r.created -= age_s
        return r

    tap.handle(record("watchdog", age_s=30.0))
    tap.handle(record("watchdog", age_s=20.0))
    assert tap.recent() == ""  # too old for the status row
    tap.handle(record("lost the sensor"))
    assert tap.recent() == "warning: lost the sensor"
    assert tap.summary() == [("warning: watchdog", 2), ("warning: lost the sensor", 1)]
    log = logging.getLogger("test.demo.tap")
    log.addHandler(tap)
    try:
        log.warning("seen")
        log.info("chatter")  # below the tap's level: not kept
    finally:
        log.removeHandler(tap)
    assert [r.getMessage() for r in tap.records][-2:] == ["lost the sensor", "seen"]
