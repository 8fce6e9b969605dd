"""``scanseg`` child processes of the harness (and of its tests).

A child runs ``python -m service.cli.main ARGV`` with stdin closed and without the caller's
``SCANSEG_*`` environment (a developer's settings must not change what a benchmark measures).
:func:`fakesensor_port` reads the port from the line a ``scanseg fakesensor --port 0`` child
prints once it listens; :func:`stop_process` stops any child without hanging (SIGTERM, then
SIGKILL). :func:`wait_serve_ready` waits for a ``scanseg serve`` child to have its kernels
compiled (numba; once after an install or an edit of the sources that can take longer than a
whole measurement), so that a benchmark's clock starts when serve can take scans.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from typing import IO, Any

from scanseg.errors import ScansegError

#: what the fake sensor prints once it listens: ``... port(s) N, CoLa-A``
_PORTS_RE = re.compile(r"port\(s\) (\d+)")
#: what ``scanseg serve`` logs once its kernels are compiled or loaded from numba's cache, before
#: it asks its sensors for scans
SERVE_READY_MARK = b"lines packer ready"
#: s serve may spend compiling its kernels (an empty numba cache: 80 s on the 2-core test machine)
SERVE_COMPILE_CAP_S = 900.0
#: s of compiling after which :func:`wait_serve_ready` says on stderr what it waits for
SERVE_NOTICE_S = 5.0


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


def stderr_tail(f: IO[bytes], n: int = 6) -> str:
    """The last ``n`` non-blank lines of a child's stderr file ``f``, joined by `` | ``."""
    f.flush()
    f.seek(0)
    lines = [x.strip() for x in f.read().decode(errors="replace").splitlines() if x.strip()]
    return " | ".join(lines[-n:]) or "(nothing on stderr)"


def serve_ready(f: IO[bytes]) -> bool:
    """Whether a serve child has logged :data:`SERVE_READY_MARK` on its stderr file ``f``, read
    without moving the file offset that the child writes at (the two share it)."""
    fd = f.fileno()
    return SERVE_READY_MARK in os.pread(fd, os.fstat(fd).st_size, 0)


def _raise_if_exited(serve: subprocess.Popen[Any], err: IO[bytes]) -> None:
    """:class:`ScansegError` with serve's exit status and the tail of its stderr, once it ended."""
    if serve.poll() is not None:
        why = stderr_tail(err)
        raise ScansegError(f"scanseg serve exited with status {serve.returncode}: {why}")


def wait_serve_ready(
    serve: subprocess.Popen[Any],
    err: IO[bytes],
    started: float,
    who: str,
    cap_s: float = SERVE_COMPILE_CAP_S,
) -> float:
    """Block until ``serve`` (its stderr going to the file ``err``) has logged
    :data:`SERVE_READY_MARK` -> the s from ``started`` (its spawn, ``time.monotonic()``) until
    then. After :data:`SERVE_NOTICE_S` s of compiling, says once on stderr, as ``who``, what it
    waits for. :class:`ScansegError` when serve exits first or takes over ``cap_s`` s."""
    told = False
    while not serve_ready(err):
        _raise_if_exited(serve, err)
        waited = time.monotonic() - started
        if waited > cap_s:
            raise ScansegError(
                f"scanseg serve did not compile its kernels within {cap_s:g} s: {stderr_tail(err)}"
            )
        if not told and waited > SERVE_NOTICE_S:
            told = True
            print(
                f"{who}: scanseg serve is compiling its kernels (numba; once after an install or "
                "an edit of the sources), the measurement starts after",
                file=sys.stderr,
                flush=True,
            )
        time.sleep(0.05)
    return time.monotonic() - started


def wait_first_lines(
    serve: subprocess.Popen[Any], err: IO[bytes], arrived: Callable[[float], bool], timeout: float
) -> None:
    """After :func:`wait_serve_ready`: wait ``timeout`` s at most for serve's first lines.
    ``arrived(s)`` waits up to ``s`` and says whether they came. :class:`ScansegError` when serve
    exits first or they do not come."""
    deadline = time.monotonic() + timeout
    while not arrived(0.1):
        _raise_if_exited(serve, err)
        if time.monotonic() > deadline:
            raise ScansegError(
                f"no lines from scanseg serve within {timeout:g} s of its kernels being ready: "
                f"{stderr_tail(err)}"
            )
