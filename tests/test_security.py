"""Security defaults (issue 5): the fake sensor and the service bind loopback unless told
otherwise; the device password never appears in logs (DEBUG included), status, config or error
texts; writes on ``<prefix>/config`` are refused unless enabled. The TLS + access-control zenoh
config in deploy/ is exercised by tests/service/test_deploy.py.
"""

from __future__ import annotations

import argparse
import logging
import os
import re
import subprocess
import sys
import threading
import time
from pathlib import Path

import msgpack
import pytest
import zenoh

from driver.session import password_hash
from fakesensor import device as fake_device
from fakesensor.server import FakeSensor
from harness.procs import spawn_scanseg
from service import config as config_mod
from service.cli import serve as serve_cli
from service.cli.serve import build_pipeline
from service.config import SensorSettings
from service.zenoh_config import ZenohSettings, open_session
from tests.service.conftest import free_port

SECRET = "Sq7-unIque-pAss-93zx"
LOOPBACK4 = "0100007F"  # 127.0.0.1 in /proc/net/tcp byte order
LOOPBACK6 = "00000000000000000000000001000000"  # ::1


def bound_sockets(pid: int) -> list[tuple[str, str, int]]:
    """``(proto, local address hex, port)`` of every TCP socket in LISTEN and every UDP socket
    the process ``pid`` holds (from /proc/<pid>/fd and /proc/<pid>/net/{tcp,tcp6,udp,udp6})."""
    inodes = set()
    for fd in os.listdir(f"/proc/{pid}/fd"):
        try:
            target = os.readlink(f"/proc/{pid}/fd/{fd}")
        except OSError:
            continue
        m = re.fullmatch(r"socket:\[(\d+)\]", target)
        if m:
            inodes.add(m.group(1))
    out = []
    for proto in ("tcp", "tcp6", "udp", "udp6"):
        try:
            lines = Path(f"/proc/{pid}/net/{proto}").read_text().splitlines()[1:]
        except OSError:
            continue
        for line in lines:
            f = line.split()
            addr, port = f[1].split(":")
            state, inode = f[3], f[9]
            if inode in inodes and (proto.startswith("udp") or state == "0A"):
                out.append((proto, addr, int(port, 16)))
    return out


def all_loopback(socks: list[tuple[str, str, int]]) -> bool:
    return all(a in (LOOPBACK4, LOOPBACK6) for _, a, _ in socks)


def _spawn(*argv: str) -> subprocess.Popen[str]:
    return spawn_scanseg(argv, text=True)


def _stop(p: subprocess.Popen[str]) -> tuple[str, str]:
    if p.poll() is None:
        p.terminate()
    try:
        return p.communicate(timeout=10)
    except subprocess.TimeoutExpired:
        p.kill()
        return p.communicate()


# --- loopback by default --------------------------------------------------------------------------


def test_fake_sensor_binds_loopback_by_default():
    fs = FakeSensor()  # the defaults: on at once
    fs.start()
    try:
        assert fs.host == "127.0.0.1"
        assert [s.getsockname()[0] for s in fs._listeners] == ["127.0.0.1"] * len(fs.ports)
    finally:
        fs.close()


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_fakesensor_and_serve_processes_listen_only_on_loopback():
    fake = _spawn("fakesensor", "--port", "0", "--warmup", "0.05", "--spinup", "0.05")
    serve = None
    try:
        m = re.search(r"port\(s\) (\d+)", fake.stdout.readline())
        assert m, _stop(fake)
        fake_socks = bound_sockets(fake.pid)
        assert any(p == int(m.group(1)) for _, _, p in fake_socks), fake_socks
        assert all_loopback(fake_socks), fake_socks
        port = free_port()
        serve = _spawn("serve", "--sensor", f"tcp://127.0.0.1:{m.group(1)}",
                       "--listen", f"tcp/127.0.0.1:{port}", "--name", "sec")  # fmt: skip
        got = threading.Event()
        with open_session(ZenohSettings(connect=(f"tcp/127.0.0.1:{port}",)), "echo") as s:
            s.declare_subscriber("scanseg/sec/lines", zenoh.handlers.Callback(lambda _: got.set()))
            assert got.wait(30), _stop(serve)
            socks = bound_sockets(serve.pid)
        # the zenoh listener is there, and nothing listens beyond loopback (no multicast
        # scouting socket, no tcp/[::]:0 default listener)
        assert (("tcp", LOOPBACK4, port)) in socks, socks
        assert all_loopback(socks), socks
        assert all_loopback(bound_sockets(fake.pid))
    finally:
        if serve is not None:
            _stop(serve)
        _stop(fake)


def _serve_args(*argv: str) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    serve_cli.add_arguments(parser)
    return parser.parse_args(list(argv))


def test_serve_defaults_are_loopback_and_read_only(monkeypatch):
    for k in list(os.environ):
        if k.startswith("SCANSEG_"):
            monkeypatch.delenv(k)
    settings = config_mod.resolve(_serve_args("--sensor", "synthetic://office?rate=50"))
    listen, _connect = settings.zenoh.endpoints("serve")
    assert listen == ("tcp/127.0.0.1:7447",)
    assert settings.zenoh.multicast is False
    assert settings.allow_config_writes is False
    ns = argparse.ArgumentParser()
    from service.cli import fakesensor as fakesensor_cli

    fakesensor_cli.add_arguments(ns)
    assert ns.parse_args([]).host == "127.0.0.1"


# --- config writes off by default ---------------------------------------------------------------


def test_config_write_is_refused_by_default():
    port = free_port()
    ep = f"tcp/127.0.0.1:{port}"
    settings = config_mod.resolve(_serve_args("--sensor", "synthetic://office?rate=50"))
    sensor = SensorSettings(name="ro", url="synthetic://office?rate=50")
    with (
        open_session(ZenohSettings(listen=(ep,)), "serve") as daemon,
        open_session(ZenohSettings(connect=(ep,)), "echo") as client,
    ):
        pipeline = build_pipeline(daemon, sensor, allow_config_writes=settings.allow_config_writes)
        pipeline.start()
        try:
            deadline = time.monotonic() + 10
            replies: list = []
            while not replies and time.monotonic() < deadline:
                replies = list(client.get("scanseg/ro/config", timeout=2.0))
            assert replies and replies[0].ok is not None
            before = msgpack.unpackb(replies[0].ok.payload.to_bytes(), raw=False)
            assert before["method"] == "hybrid"
            write = list(
                client.get("scanseg/ro/config", payload=msgpack.packb({"method": "split"}),
                           timeout=2.0)
            )  # fmt: skip
            assert write and write[0].ok is None and write[0].err is not None
            assert "writ" in write[0].err.payload.to_string().lower()
            after = list(client.get("scanseg/ro/config", timeout=2.0))
            assert msgpack.unpackb(after[0].ok.payload.to_bytes(), raw=False)["method"] == "hybrid"
        finally:
            assert pipeline.stop(timeout=1.5)


# --- the password --------------------------------------------------------------------------------


def _secret_forms() -> list[str]:
    h = password_hash(SECRET)
    return [SECRET, SECRET.lower(), f"{h:08X}", f"{h:08x}", str(h)]


def _assert_no_secret(text: str, where: str) -> None:
    for form in _secret_forms():
        assert form not in text, f"{form!r} in {where}"


@pytest.mark.parametrize("accepted", [True, False], ids=["accepted", "refused"])
def test_password_never_in_logs_status_config_or_errors(accepted, monkeypatch, caplog):
    if accepted:  # this device's level-3 password is ours
        monkeypatch.setitem(fake_device.PASSWORD_HASHES, 3, password_hash(SECRET))
    caplog.set_level(logging.DEBUG)
    fs = FakeSensor()  # the defaults: on at once
    fs.start()
    port = free_port()
    ep = f"tcp/127.0.0.1:{port}"
    statuses: list[bytes] = []
    lock = threading.Lock()
    sensor = SensorSettings(name="pw", url=f"tcp://127.0.0.1:{fs.ports[0]}", password=SECRET)
    texts = [repr(sensor), str(sensor.public())]
    try:
        with (
            open_session(ZenohSettings(listen=(ep,)), "serve") as daemon,
            open_session(ZenohSettings(connect=(ep,)), "echo") as client,
        ):

            def on_status(s: zenoh.Sample) -> None:
                with lock:
                    statuses.append(s.payload.to_bytes())

            client.declare_subscriber("scanseg/pw/status", zenoh.handlers.Callback(on_status))
            pipeline = build_pipeline(daemon, sensor, allow_config_writes=False, status_period=0.1)
            pipeline.start()
            try:
                deadline = time.monotonic() + 20
                while time.monotonic() < deadline:
                    if accepted and pipeline._lines_out >= 3:
                        break
                    if not accepted and pipeline.failed:
                        break
                    time.sleep(0.02)
                assert pipeline.failed is not accepted, pipeline.status()
                time.sleep(0.3)  # a few status messages more
                cfg = list(client.get("scanseg/pw/config", timeout=2.0))
                assert cfg and cfg[0].ok is not None
                texts.append(repr(msgpack.unpackb(cfg[0].ok.payload.to_bytes(), raw=False)))
                texts.append(repr(pipeline.status()))
                source = pipeline.source
                if source is not None:
                    texts += [repr(source), repr(getattr(source, "config", None))]
                if pipeline.exception is not None:
                    exc = pipeline.exception
                    texts += [str(exc), repr(exc), repr(exc.args), str(exc.__cause__)]
                    texts.append(str(pipeline.error))
            finally:
                pipeline.stop(timeout=1.5)
    finally:
        fs.close()
    with lock:
        assert statuses
        for raw in statuses:
            texts.append(repr(msgpack.unpackb(raw, raw=False)))
            texts.append(raw.decode("latin-1"))
    if not accepted:
        assert "SetAccessMode" in str(pipeline.error) or "password" in str(pipeline.error)
    # the service's own log records (driver, session, pipeline, serve), at DEBUG; the fake
    # sensor is the device: it logs what arrived on the wire, as a device would
    ours = [r for r in caplog.records if not r.name.startswith("fakesensor")]
    assert ours  # DEBUG logging was on and the driver said things
    _assert_no_secret("\n".join(r.getMessage() for r in ours), "log records")
    _assert_no_secret("\n".join(texts), "status / config / repr / error texts")
