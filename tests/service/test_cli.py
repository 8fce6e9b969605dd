"""The CLI frame: exit codes, usage errors, environment defaults."""

from __future__ import annotations

import subprocess
import sys

from service.cli.main import main


def test_help_lists_commands(capsys):
    assert main([]) == 2
    out = capsys.readouterr().out
    assert "usage: scanseg" in out


def test_unknown_command_is_usage_error(capsys):
    assert main(["no-such-command"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and err[-1] == "\n" and err.count("\n") == 1


def test_console_script_runs():
    proc = subprocess.run(
        [sys.executable, "-m", "service.cli.main", "--help"], capture_output=True, text=True
    )
    assert proc.returncode == 0
    assert "scanseg" in proc.stdout
