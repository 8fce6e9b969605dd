"""``scanseg fakesensor``: flags, fault grammar in --help, bad usage, a short real run."""

from __future__ import annotations

import re
import socket
import subprocess
import sys

from service.cli.main import main


def test_help_documents_the_fault_grammar(capsys):
    try:
        main(["fakesensor", "--help"])
    except SystemExit as exc:
        assert exc.code == 0
    out = capsys.readouterr().out
    for word in ("--fault SPEC", "disconnect:after=N", "corrupt-checksum", "restart:after=N"):
        assert word in out


def test_bad_fault_is_a_usage_error(capsys):
    assert main(["fakesensor", "--port", "0", "--fault", "explode:now=1"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and "unknown kind 'explode'" in err


def test_short_run_serves_a_client():
    cmd = [sys.executable, "-m", "service.cli.main", "fakesensor", "--port", "0", "--port", "0"]
    cmd += ["--warmup", "0", "--duration", "5", "--dialect", "a", "--scene", "hall"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        line = proc.stdout.readline()
        m = re.search(r"port\(s\) (\d+), (\d+),", line)
        assert m, line
        ports = [int(m.group(1)), int(m.group(2))]
        for port in ports:
            with socket.create_connection(("127.0.0.1", port), timeout=5) as s:
                s.sendall(b"\x02sRN DeviceIdent\x03")
                assert (
                    s.recv(100)
                    == b"\x02sRA DeviceIdent 10 LMS10x_FieldEval 10 V1.36-21.10.2010\x03"
                )
    finally:
        proc.terminate()
        _, err = proc.communicate(timeout=10)
    assert proc.returncode == 0
    assert "connected" in err and "sRN DeviceIdent" in err  # each client and command is logged


def test_walking_flags_are_checked(capsys, tmp_path):
    assert main(["fakesensor", "--port", "0", "--speed", "1"]) == 2
    assert "a speed needs a path" in capsys.readouterr().err
    (tmp_path / "route.txt").write_text("0 0\nnorth\n")
    assert main(["fakesensor", "--port", "0", "--path", str(tmp_path / "route.txt")]) == 2
    assert "route.txt:2: not numbers" in capsys.readouterr().err


def test_defaults_are_a_device_that_has_been_on():
    import argparse

    from service.cli.fakesensor import add_arguments

    p = argparse.ArgumentParser()
    add_arguments(p)
    args = p.parse_args([])
    assert (args.warmup, args.spinup) == (0.0, 0.0)


def test_mirror_phase_flag_reaches_the_device():
    """``--mirror-phase MS`` (ms) becomes the device's ``mirror_phase_s`` (s); none by default."""
    import argparse

    from fakesensor.server import FakeSensor
    from service.cli.fakesensor import add_arguments

    p = argparse.ArgumentParser()
    add_arguments(p)
    assert p.parse_args([]).mirror_phase is None
    assert p.parse_args(["--mirror-phase", "13.5"]).mirror_phase == 13.5
    assert FakeSensor(mirror_phase=0.0135).config.mirror_phase_s == 0.0135
    assert FakeSensor().config.mirror_phase_s is None
