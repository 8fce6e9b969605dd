"""``scanseg serve`` on the real chain: the fake LMS100 over TCP -> driver -> segmenter -> zenoh,
including a fault the daemon must survive and a login it must refuse without leaking secrets."""

from __future__ import annotations

import time

import numpy as np
import pytest

from harness.bench.junk import JunkServer
from service import schema
from tests.service.conftest import free_port

from .test_serve import start_serve, watch


def test_lines_for_every_scan_over_tcp(procs, client_factory, fake_lms_factory):
    fs = fake_lms_factory(frequency=50.0, beams=541)
    url = f"tcp://127.0.0.1:{fs.ports[0]}"
    p, ep = start_serve(procs, "--sensor", url, "--step", "0.5", "--name", "lms")
    _, col = watch(client_factory, ep, "scanseg/lms/*")
    assert col.wait_for(lambda c: len(c.of("lms/lines")) >= 50, 30)
    assert col.wait_for(lambda c: len(c.of("lms/scan")) >= 50, 30)
    status_seen = col.wait_for(lambda c: len(c.of("lms/status")) >= 1, 10)
    p.terminate(timeout=2.0)
    assert p.popen.returncode == 0 and status_seen
    scans = {m.seq: m for m in (schema.unpack_scan(b) for _, b, _ in col.of("lms/scan"))}
    lines = [schema.unpack_lines(b) for _, b, _ in col.of("lms/lines")]
    got = {m.scan_seq for m in lines}
    both = sorted(got & set(scans))
    assert len(both) >= 45
    # every scan the subscriber saw from the start of its window has its lines, and vice versa
    first, last = both[0], both[-1]
    assert {s for s in scans if first <= s <= last} == {s for s in got if first <= s <= last}
    scan = scans[first]
    assert scan.ranges.shape == (541,) and scan.angle_increment == pytest.approx(np.radians(0.5))
    assert scan.scan_period == pytest.approx(0.02, rel=0.05)
    assert scan.stamp - 1.0 < scan.scan_time < scan.stamp
    counters = [scans[s].scan_counter for s in both]
    assert np.all(np.diff(counters) >= 1)  # device counter goes up; gaps would be lost scans
    st = schema.unpack_status(col.of("lms/status")[-1][1])
    assert st.device is not None and st.device["dialect"] in ("A", "B")
    assert st.device["scan_frequency_hz"] == 50.0 and st.device["resolution_deg"] == 0.5
    assert st.config["url"] == url and st.scans_in >= 50
    # where the time went, stage by stage, for scans from the driver (no timing asserted)
    assert list(st.stages_ms) == ["receive", "decode", "handoff", "segment", "encode", "put"]
    for stage in st.stages_ms.values():
        assert 0 <= stage["p50"] <= stage["p99"] <= stage["max"] and stage["n"] >= 1
    assert st.config["prewarm_ms"] == 0 and st.source["prewarm_runs"] == 0  # off by default


def test_the_device_status_poll_shows_in_the_status_while_lines_flow(
    procs, client_factory, fake_lms_factory
):
    fs = fake_lms_factory()
    url = f"tcp://127.0.0.1:{fs.ports[0]}"
    p, ep = start_serve(
        procs,
        "--sensor",
        url,
        "--name",
        "st",
        "--status-poll",
        "0.2",
        "--handoff",
        "inline",
        "--prewarm-ms",
        "0.5",
    )
    _, col = watch(client_factory, ep, "scanseg/st/*")

    def polled(c) -> bool:
        st = [schema.unpack_status(b) for _, b, _ in c.of("st/status")]
        return any(s.source.get("stlms_answers", 0) >= 3 for s in st)

    assert col.wait_for(polled, 30)
    n = len(col.of("st/lines"))
    assert col.wait_for(lambda c: len(c.of("st/lines")) >= n + 25, 20)
    p.terminate(timeout=2.0)
    st = schema.unpack_status(col.of("st/status")[-1][1])
    src = st.source
    assert src["stlms_state"] == 7 and src["stlms_state_name"] == "ready for measurement"
    assert src["stlms_temperature_ok"] is True and src["stlms_unanswered"] == 0
    assert src["stlms_not_measuring"] == 0 and st.reconnects == 0
    assert st.config["status_poll_s"] == 0.2 and st.config["handoff"] == "inline"
    # the codec warmed up before scans, between the polls, and the status says how often
    assert st.config["prewarm_ms"] == 0.5 and src["prewarm_runs"] >= 1


def test_junk_from_the_sensor_shows_in_the_status_while_it_comes(procs, client_factory):
    junk = bytes(range(3, 256)) * 256  # no 0x02: never a frame start; 64768 bytes
    with JunkServer(junk, 0.01) as srv:
        url = srv.url
        p, ep = start_serve(procs, "--sensor", url, "--name", "junk", "--dialect", "a")
        _, col = watch(client_factory, ep, "scanseg/junk/*")

        def probing(s) -> bool:  # junk counted while the probe still waits for its answer
            src = s.source
            return (
                s.state == "connecting"
                and src.get("garbage_bytes", 0) > 0
                and src.get("corrupt_telegrams", 0) >= 1
            )

        def seen(c) -> bool:
            st = [schema.unpack_status(b) for _, b, _ in c.of("junk/status")]
            named = any("bytes that form no telegram" in (s.error or "") for s in st)
            return named and any(probing(s) for s in st)

        assert col.wait_for(seen, 40)
        p.terminate(timeout=3.0)
    st = [schema.unpack_status(b) for _, b, _ in col.of("junk/status")]
    assert not any(s.lines_out for s in st)
    assert st[-1].source["garbage_bytes"] > 200_000 and st[-1].source["timeouts"] == 0


def test_disconnects_are_survived_and_counted(procs, client_factory, fake_lms_factory):
    fs = fake_lms_factory(faults=["disconnect:after=30,count=1"])
    p, ep = start_serve(procs, "--sensor", f"tcp://127.0.0.1:{fs.ports[0]}", "--name", "f")
    _, col = watch(client_factory, ep, "scanseg/f/*")

    def recovered(c) -> bool:
        st = [schema.unpack_status(b) for _, b, _ in c.of("f/status")]
        return any(s.reconnects >= 1 and s.state == "streaming" for s in st)

    assert col.wait_for(recovered, 30)
    n = len(col.of("f/lines"))
    assert col.wait_for(lambda c: len(c.of("f/lines")) >= n + 25, 20)  # streaming again
    p.terminate(timeout=2.0)
    assert p.popen.returncode == 0


def test_wrong_password_is_refused_without_leaking_it(procs, tmp_path, fake_lms_factory):
    fs = fake_lms_factory()
    secret = "not-the-password-7f3a"
    cfg = tmp_path / "s.toml"
    cfg.write_text(f'[[sensor]]\nurl = "tcp://127.0.0.1:{fs.ports[0]}"\npassword = "{secret}"\n')
    p = procs("serve", "--config", str(cfg), "--listen", f"tcp/127.0.0.1:{free_port()}")
    t0 = time.monotonic()
    out, err = p.popen.communicate(timeout=60)
    assert p.popen.returncode == 1, err
    assert time.monotonic() - t0 < 60
    assert secret not in out and secret not in err
    assert err.splitlines()[-1].startswith("error: ")


def test_a_dirty_front_screen_shows_in_scans_status_and_log(
    procs, client_factory, fake_lms_factory
):
    # from its 60th scan on the device reports a contamination warning, for good
    fs = fake_lms_factory(faults=["status:code=2,after=60"])
    p, ep = start_serve(procs, "--sensor", f"tcp://127.0.0.1:{fs.ports[0]}", "--name", "d")
    _, col = watch(client_factory, ep, "scanseg/d/*")

    def warned(c) -> bool:
        return any(
            schema.unpack_status(b).device_health == "warning" for _, b, _ in c.of("d/status")
        )

    assert col.wait_for(warned, 30)
    p.terminate(timeout=2.0)
    _, err = p.close()
    statuses = [schema.unpack_status(b) for _, b, _ in col.of("d/status")]
    st = next(s for s in statuses if s.device_health == "warning")
    assert st.source["device_flags"] == ["contamination_warning"]
    assert st.source["device_status"] == [2, 0] and st.source["contamination_warning_scans"] > 0
    assert st.source["device_error_scans"] == 0
    scans = [schema.unpack_scan(b) for _, b, _ in col.of("d/scan")]
    assert (2, 0) in {s.device_status for s in scans}
    assert "the device reports contamination_warning (status 02 00)" in err
    # logged when it appears, not per scan (a run that starts inside it shows 03 00 first: the
    # start-up bit with it)
    assert err.count("contamination_warning (status 02 00)") == 1
