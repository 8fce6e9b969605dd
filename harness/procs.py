"""``scanseg`` child processes of the harness (and of its tests).

A child runs ``python -m service.cli.main ARGV`` with stdin closed and without the caller's
``SCANSEG_*`` environment (a developer's settings must not change what a benchmark measures).
:func:`fakesensor_port` reads the port from the line a ``scanseg fakesensor --port 0`` child
prints once it listens; :func:`stop_process` stops any child without hanging (SIGTERM, then
SIGKILL).
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
import time
from collections.abc import Sequence
from typing import IO, Any

#: what the fake sensor prints once it listens: ``... port(s) N, CoLa-A``
_PORTS_RE = re.compile(r"port\(s\) (\d+)")


def scanseg_env() -> dict[str, str]:
    """This process's environment without the ``SCANSEG_*`` variables."""
    return {k: v for k, v in os.environ.items() if not k.startswith("SCANSEG_")}


def spawn_scanseg(
    argv: Sequence[str],
    *,
    stdout: int | IO[Any] | None = subprocess.PIPE,
    stderr: int | IO[Any] | None = subprocess.PIPE,
    text: bool = False,
) -> subprocess.Popen[Any]:
    """Start ``scanseg ARGV`` (stdout and stderr piped unless told otherwise)."""
    return subprocess.Popen(
        [sys.executable, "-m", "service.cli.main", *argv],
        stdin=subprocess.DEVNULL,
        stdout=stdout,
        stderr=stderr,
        text=text,
        env=scanseg_env(),
    )


def fakesensor_port(line: str | bytes) -> int | None:
    """The port named in the first line a ``scanseg fakesensor`` child prints, ``None`` when the
    line is something else (it did not start)."""
    if isinstance(line, bytes):
        line = line.decode(errors="replace")
    m = _PORTS_RE.search(line)
    return int(m.group(1)) if m else None


def stop_process(proc: subprocess.Popen[Any], timeout: float = 5.0) -> float:
    """SIGTERM ``proc`` if it still runs, SIGKILL it after ``timeout`` s; the seconds until it
    exited."""
    t0 = time.monotonic()
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    return time.monotonic() - t0
