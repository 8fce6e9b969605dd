"""``scanseg serve`` and ``scanseg echo`` as subprocesses, seen through real zenoh sessions."""

from __future__ import annotations

import json
import os
import signal
import time

import msgpack
import pytest
import zenoh

from service import schema
from service.cpu_latency import DEVICE, current_limit_us

from .conftest import Collector, free_port

SYNTH = "synthetic://office?rate=50&cache=16"


def start_serve(procs, *argv, env=None):
    """``scanseg serve`` on a free port (retried if another process took the port)."""
    for _ in range(5):
        ep = f"tcp/127.0.0.1:{free_port()}"
        p = procs("serve", "--listen", ep, *argv, env=env)
        try:
            p.popen.wait(1.0)  # it either keeps running or failed to bind
        except Exception:
            return p, ep
        _, err = p.close()
        if "cannot open the zenoh session" not in err:
            raise AssertionError(f"serve exited early: {err}")
    raise AssertionError("no free port for serve")


def watch(client_factory, ep, key="scanseg/**"):
    client = client_factory(ep)
    col = Collector()
    client.declare_subscriber(key, zenoh.handlers.Callback(col.on_sample))
    client.liveliness().declare_subscriber(key, zenoh.handlers.Callback(col.on_alive), history=True)
    return client, col


def test_status_and_liveliness_live_and_die_with_the_daemon(procs, client_factory):
    p, ep = start_serve(procs, "--sensor", SYNTH, "--name", "front")
    client, col = watch(client_factory, ep)
    assert col.wait_for(lambda c: ("scanseg/front/alive", "up") in c.alive, 20)
    assert col.wait_for(lambda c: len(c.of("front/status")) >= 2, 20)
    assert col.wait_for(lambda c: len(c.of("front/lines")) >= 10, 20)
    status = schema.unpack_status(col.of("front/status")[-1][1])
    assert status.sensor == "front" and status.state == "streaming"
    assert status.config["url"] == SYNTH and status.config["method"] == "hybrid"
    assert status.device is not None and status.scans_in > 0 and status.lines_out > 0
    assert status.cpu > 0 and status.rss_bytes > 0 and status.latency_ms["n"] > 0
    elapsed = p.terminate(timeout=2.0)  # SIGTERM: sensor stopped, session closed within 2 s
    assert p.popen.returncode == 0, p.close()
    assert elapsed < 2.0
    assert col.wait_for(lambda c: ("scanseg/front/alive", "down") in c.alive, 10)
    last = schema.unpack_status(col.of("front/status")[-1][1])
    assert last.state == "stopped"  # the daemon's goodbye
    alive = [r.ok for r in client.liveliness().get("scanseg/**", timeout=1.0) if r.ok]
    assert alive == []
    _, err = p.close()
    assert "stopped in" in err


def test_two_sensors_from_one_config_and_the_config_queryable(procs, client_factory, tmp_path):
    cfg = tmp_path / "scanseg.toml"
    cfg.write_text(
        f'[[sensor]]\nname = "front"\nurl = "{SYNTH}"\n\n'
        f'[[sensor]]\nname = "rear"\nurl = "synthetic://corridor?rate=25&cache=8"\n'
        'method = "split"\npublish_scans = false\n'
    )
    p, ep = start_serve(procs, "--config", str(cfg), "--log-format", "json")
    client, col = watch(client_factory, ep)
    for name in ("front", "rear"):
        assert col.wait_for(lambda c, n=name: len(c.of(f"{n}/lines")) >= 5, 20), name
    assert not col.of("rear/scan") and col.of("front/scan")  # rear publishes no scans

    def ask(selector, payload=None):
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline:
            replies = list(client.get(selector, payload=payload, timeout=5.0))
            if replies:
                return replies
            time.sleep(0.05)
        raise AssertionError(f"no reply to {selector}")

    (r,) = ask("scanseg/rear/config")
    assert msgpack.unpackb(r.ok.payload.to_bytes())["method"] == "split"
    (r,) = ask("scanseg/rear/config", msgpack.packb({"method": "hybrid"}))
    assert r.err is not None and "--allow-config-writes" in r.err.payload.to_string()
    replies = ask("scanseg/*/config?key=name")
    assert sorted(msgpack.unpackb(x.ok.payload.to_bytes())["name"] for x in replies) == [
        "front",
        "rear",
    ]
    assert p.terminate(timeout=2.0) < 2.0
    _, err = p.close()
    logs = [json.loads(line) for line in err.splitlines() if line.startswith("{")]
    assert logs and all({"time", "level", "logger", "message"} <= set(x) for x in logs)
    assert any("sensor rear" in x["message"] for x in logs)


def test_config_writes_when_allowed(procs, client_factory):
    p, ep = start_serve(procs, "--sensor", SYNTH, "--allow-config-writes")
    client, col = watch(client_factory, ep)
    assert col.wait_for(lambda c: len(c.of("lms100/status")) >= 1, 20)
    deadline = time.monotonic() + 10
    replies = []
    while not replies and time.monotonic() < deadline:
        replies = list(
            client.get(
                "scanseg/lms100/config", payload=msgpack.packb({"method": "split"}), timeout=5
            )
        )
    (r,) = replies
    assert msgpack.unpackb(r.ok.payload.to_bytes())["method"] == "split"
    n = len(col.of("lms100/status"))
    assert col.wait_for(lambda c: len(c.of("lms100/status")) > n + 1, 20)
    assert schema.unpack_status(col.of("lms100/status")[-1][1]).config["method"] == "split"
    (r,) = list(
        client.get("scanseg/lms100/config", payload=msgpack.packb({"method": "x"}), timeout=5)
    )
    assert r.err is not None and "method" in r.err.payload.to_string()
    p.terminate(timeout=2.0)


def test_echo_prints_messages_and_exits_after_count(procs):
    serve, ep = start_serve(procs, "--sensor", SYNTH)
    echo = procs("echo", "--connect", ep, "--count", "30", "--format", "jsonl")
    out, err = echo.popen.communicate(timeout=30)
    assert echo.popen.returncode == 0, err
    rows = [json.loads(line) for line in out.splitlines()]
    assert len(rows) == 30
    kinds = {r["key"].rsplit("/", 1)[-1] for r in rows if "key" in r}
    assert {"scan", "lines"} <= kinds
    scan = next(r for r in rows if r.get("key", "").endswith("/scan"))
    assert scan["ranges"]["n"] == 271 and scan["v"] == 1 and scan["age_ms"] >= 0
    lines = next(r for r in rows if r.get("key", "").endswith("/lines"))
    assert all({"start", "end", "rho", "alpha"} <= set(x) for x in lines["lines"])
    text = procs("echo", "--connect", ep, "--duration", "2.5")
    out, err = text.popen.communicate(timeout=30)
    assert text.popen.returncode == 0, err
    assert "alive  scanseg/lms100 up" in out and "# rates scanseg/lms100/lines" in out
    assert any(
        line.startswith("status scanseg/lms100 state=streaming") for line in out.splitlines()
    )
    serve.terminate(timeout=2.0)


def test_usage_errors_exit_2_with_one_line(procs):
    for argv in (
        ["serve", "--sensor", SYNTH, "--step", "0.3"],
        ["serve"],
        ["serve", "--sensor", SYNTH, "--method", "nope"],
        ["serve", "--sensor", "synthetic://office?speed=1"],
        ["serve", "--sensor", SYNTH, "--cpu-latency-us", "-5"],
    ):
        p = procs(*argv, "--listen", f"tcp/127.0.0.1:{free_port()}")
        _, err = p.popen.communicate(timeout=30)
        assert p.popen.returncode == 2, (argv, err)
        assert err.startswith("error: ") and err.count("\n") == 1, err


def test_taken_listen_port_is_a_runtime_error_with_a_hint(procs, daemon_session):
    _, ep = daemon_session  # this endpoint is taken by the fixture's session
    p = procs("serve", "--sensor", SYNTH, "--listen", ep)
    _, err = p.popen.communicate(timeout=30)
    assert p.popen.returncode == 1, err
    last = err.strip().splitlines()[-1]
    assert last.startswith("error: cannot open the zenoh session") and "--listen" in last


def test_sigint_stops_as_cleanly_as_sigterm(procs, client_factory):

    p, ep = start_serve(procs, "--sensor", SYNTH, "--name", "ctrlc")
    _, col = watch(client_factory, ep)
    assert col.wait_for(lambda c: ("scanseg/ctrlc/alive", "up") in c.alive, 20)
    t0 = time.monotonic()
    p.popen.send_signal(signal.SIGINT)
    p.popen.wait(2.0)
    assert time.monotonic() - t0 < 2.0 and p.popen.returncode == 0
    assert col.wait_for(lambda c: ("scanseg/ctrlc/alive", "down") in c.alive, 10)


@pytest.mark.skipif(not os.access(DEVICE, os.W_OK), reason=f"{DEVICE} is not writable here")
def test_cpu_latency_request_is_held_while_serving_and_dropped_at_exit(procs, client_factory):
    before = current_limit_us()
    p, ep = start_serve(procs, "--sensor", SYNTH, "--name", "rt", "--cpu-latency-us", "1500")
    _, col = watch(client_factory, ep)
    assert col.wait_for(lambda c: len(c.of("rt/lines")) >= 5, 20)
    now = current_limit_us()
    assert now is not None and now <= 1500
    p.terminate(timeout=2.0)
    assert p.popen.returncode == 0, p.close()
    assert current_limit_us() == before
