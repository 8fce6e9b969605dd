"""``scanseg record`` against the fake sensor over real TCP; the file reads back as a capture."""

from __future__ import annotations

import socket

import pytest

from driver.captures import read_capture
from driver.recording import read_header, read_recording
from service.cli.main import main

fakesensor = pytest.importorskip("fakesensor.server")

QUICK = {"warmup": 0.02, "spinup": 0.05, "respin": 0.1}


@pytest.mark.parametrize("dialect", ["a", "b"])
def test_record_count_reads_back(tmp_path, capsys, dialect):
    out = tmp_path / "session.rec"
    with fakesensor.FakeSensor(dialect=dialect, **QUICK) as fs:
        url = f"tcp://{fs.host}:{fs.ports[0]}"
        rc = main(["record", "--sensor", url, "--out", str(out), "--count", "5"])
    assert rc == 0
    err = capsys.readouterr().err
    assert "recording tcp://" in err and "5 scans" in err
    assert read_header(out)["sensor"] == url
    chunks = list(read_recording(out))
    assert {c.direction for c in chunks} == {"device", "client"}
    times = [c.time_ns for c in chunks]
    assert times == sorted(times)
    items = list(read_capture(out))
    commands = [getattr(i.telegram, "command", None) for i in items]
    assert commands.count("sSN LMDscandata") >= 5
    assert "sMN SetAccessMode" in commands and "sAN SetAccessMode" in commands
    # the clean stop is in it (a scan may still arrive between the sEN and its sEA)
    assert commands[-1] == "sEA LMDscandata" and "sEN LMDscandata" in commands[-4:]
    assert not any(i.is_issue for i in items)
    login = next(i.telegram for i in items if i.telegram.command == "sMN SetAccessMode")
    assert login.args == (3, 0)  # the password hash is not kept in the file
    dialects = {i.telegram.dialect.value for i in items if i.telegram.name == "LMDscandata"}
    assert dialects == {dialect.upper()}


def test_record_duration(tmp_path, capsys):
    out = tmp_path / "d.rec"
    with fakesensor.FakeSensor(**QUICK) as fs:
        url = f"tcp://{fs.host}:{fs.ports[0]}"
        assert main(["record", "--sensor", url, "--out", str(out), "--duration", "0.3"]) == 0
    scans = [
        i for i in read_capture(out) if getattr(i.telegram, "command", "") == "sSN LMDscandata"
    ]
    assert 5 <= len(scans) <= 40  # 0.3 s at 50 Hz, whatever the machine's load


def test_record_usage_errors(tmp_path, capsys):
    out = tmp_path / "x.rec"
    assert main(["record", "--sensor", "tcp://h", "--out", str(out), "--count", "1",
                 "--duration", "1"]) == 2  # fmt: skip
    assert main(["record", "--sensor", "udp://h", "--out", str(out)]) == 2
    assert main(["record", "--sensor", "tcp://h", "--out", str(out), "--count", "0"]) == 2
    out.write_bytes(b"")
    assert main(["record", "--sensor", "tcp://h", "--out", str(out)]) == 2  # exists, no --force
    err = capsys.readouterr().err
    assert "--force" in err


def test_record_unreachable_sensor_fails_fast(tmp_path, capsys):
    s = socket.create_server(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    out = tmp_path / "none.rec"
    assert main(["record", "--sensor", f"tcp://127.0.0.1:{port}", "--out", str(out)]) == 1
    assert "connect failed" in capsys.readouterr().err


def test_record_mcap_with_lines(tmp_path, capsys):
    out = tmp_path / "s.rec"
    mcap = tmp_path / "s.mcap"
    with fakesensor.FakeSensor(dialect="b", **QUICK) as fs:
        url = f"tcp://{fs.host}:{fs.ports[0]}"
        rc = main(["record", "--sensor", url, "--out", str(out), "--mcap", str(mcap),
                   "--count", "4"])  # fmt: skip
    assert rc == 0
    assert "s.mcap: 4 scans" in capsys.readouterr().err
    data = mcap.read_bytes()
    magic = b"\x89MCAP0\r\n"
    assert data.startswith(magic) and data.endswith(magic)
    # the summary section names both channels and their Foxglove schemas
    assert b"/scan" in data and b"/lines" in data
    assert b"foxglove.LaserScan" in data and b"foxglove.SceneUpdate" in data
    # the recording written alongside holds the same scans
    scans = [
        i for i in read_capture(out) if getattr(i.telegram, "command", "") == "sSN LMDscandata"
    ]
    assert len(scans) >= 4


def test_record_needs_an_output(tmp_path, capsys):
    assert main(["record", "--sensor", "tcp://127.0.0.1:9", "--count", "1"]) == 2
    assert "--mcap" in capsys.readouterr().err
