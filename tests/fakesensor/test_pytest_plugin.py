"""The pytest plugin: ``fake_lms`` (shared, reset per test) and ``fake_lms_factory``, and a user's
own test that uses them without importing the project."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import textwrap

from tests.fakesensor.clients import stx as _stx
from tests.fakesensor.conftest import RawClient


def test_fake_lms_is_on_and_measuring(fake_lms):
    assert fake_lms.host == "127.0.0.1" and fake_lms.port > 0
    assert fake_lms.url == f"tcp://127.0.0.1:{fake_lms.port}"
    with RawClient(fake_lms.port) as c:
        assert c.one_read(_stx("sRN STlms")).startswith(b"\x02sRA STlms 7 ")
        assert c.one_read(_stx("sEN LMDscandata 1")) == _stx("sEA LMDscandata 1")
        scans = c.scans(3)
    assert all(s.channel("DIST1").values.shape == (541,) for s in scans)
    assert fake_lms.truth(scans[-1].scan_counter) is not None  # the office scene


def test_fake_lms_is_reset_for_every_test(fake_lms_server):
    first = fake_lms_server.fresh()
    with RawClient(first.port) as c:
        assert c.one_read(_stx("sMN SetAccessMode 03 F4724744")) == _stx("sAN SetAccessMode 1")
        assert c.one_read(_stx("sWN EIHstCola 1")) == _stx("sWA EIHstCola")
    assert first.device.dialect.value == "B" and first.stats().commands == 2
    again = fake_lms_server.fresh()
    assert again is first and again.port == first.port  # the same server, as new
    assert again.device.dialect.value == "A" and again.stats().commands == 0
    again.close()
    assert not fake_lms_server.fresh().closed  # closed by a test: the next one gets a new one


def test_factory_options(fake_lms_factory):
    fs = fake_lms_factory(dialect="b", beams=1081, scene="hall", faults=["status:code=2"])
    assert fs.config.frequency == 2500 and fs.config.resolution == 2500  # 1081 beams: 25 Hz
    two = fake_lms_factory(ports=2, frequency=25.0)
    assert len(set(two.ports)) == 2 and two.config.resolution == 5000
    with RawClient(fs.port) as c:
        c.send(bytes.fromhex("020202020000001173454e204c4d447363616e64617461200133"))
        (scan,) = c.scans(1)
    assert scan.channel("DIST1").values.shape == (1081,) and scan.device_status == (3, 0)


def test_a_users_own_test_passes_without_importing_the_project(tmp_path):
    (tmp_path / "test_my_client.py").write_text(
        textwrap.dedent(
            """
            import socket

            def test_my_client_streams(fake_lms):
                with socket.create_connection((fake_lms.host, fake_lms.port), timeout=5) as s:
                    s.sendall(b"\\x02sEN LMDscandata 1\\x03")
                    data = b""
                    while data.count(b"\\x02sSN LMDscandata ") < 3:
                        data += s.recv(65536)
                assert data.startswith(b"\\x02sEA LMDscandata 1\\x03")

            def test_my_client_sees_a_cola_b_device(fake_lms_factory):
                lms = fake_lms_factory(dialect="b", faults=["drop:command=sRN STlms"])
                with socket.create_connection((lms.host, lms.port), timeout=5) as s:
                    s.sendall(bytes.fromhex("020202020000001173524e205343646576696365737461746530"))
                    assert s.recv(100)[8:26] == b"sRA SCdevicestate "
                assert lms.url == "tcp://127.0.0.1:%d" % lms.port
            """
        )
    )
    env = {k: v for k, v in os.environ.items() if not k.startswith(("PYTEST_", "PYTHONPATH"))}
    done = subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", str(tmp_path)],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 0, done.stdout + done.stderr
    assert "2 passed" in done.stdout
    assert "scanseg" not in (tmp_path / "test_my_client.py").read_text()


def test_factory_sensors_are_closed_after_the_test(fake_lms_factory):
    fs = fake_lms_factory()
    port = fs.port
    fs.close()
    s = socket.socket()
    try:
        assert s.connect_ex(("127.0.0.1", port)) != 0  # nothing listens any more
    finally:
        s.close()
