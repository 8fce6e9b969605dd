"""Junk from the sensor: what the status says while a "sensor" answers nothing but junk.

``scanseg bench junk [--megabytes 70] [--rate MIB_S] [--duration 6] [--never-ending] [--json]``
starts a TCP
server on 127.0.0.1 (:class:`JunkServer`) that sends, on every connection, random bytes without
0x02 (so never a frame start; ``--never-ending``: one STX first, then printable bytes only, a
CoLa-A frame that never ends) as fast as the reader takes them (or at ``--rate``) until
``--megabytes`` are out in all, then nothing. ``scanseg serve`` connects to it; every status
message of ``--duration`` seconds, counted from serve having its kernels ready (``t_s``, s since
then), is printed: the state, the junk counted so far
(``garbage_bytes``, ``unframed_bytes``, ``corrupt_telegrams``), ``timeouts``, ``reconnects`` and
``error``.
"""

from __future__ import annotations

import argparse
import json
import random
import socket
import subprocess
import tempfile
import threading
import time
from typing import Any

from harness.procs import spawn_scanseg, stop_process, wait_serve_ready
from scanseg.errors import ConfigError

#: bytes of junk per send
CHUNK = 1 << 16


class JunkServer:
    """A "sensor" on 127.0.0.1 that answers only junk: every connection gets ``first`` once, then
    ``chunk`` (bytes without 0x02) again and again, ``pause_s`` apart, until ``limit`` bytes went
    out over all connections (None: no limit) or the server closes. ``first=b"\\x02sRA "`` and
    a printable ``chunk`` make a frame that never ends."""

    def __init__(
        self, chunk: bytes, pause_s: float, first: bytes = b"", limit: int | None = None
    ) -> None:
        if 2 in chunk:
            raise ValueError("junk must not contain 0x02 (a frame start)")
        self.chunk = chunk
        self.pause_s = pause_s
        self.first = first
        self.limit = limit
        self.sent = 0
        self._srv = socket.create_server(("127.0.0.1", 0))
        self._srv.settimeout(0.2)
        self._done = threading.Event()
        self._threads = [threading.Thread(target=self._accept, daemon=True)]

    @property
    def url(self) -> str:
        return f"tcp://127.0.0.1:{self._srv.getsockname()[1]}"

    def _accept(self) -> None:
        while not self._done.is_set():
            try:
                conn, _ = self._srv.accept()
            except TimeoutError:
                continue
            except OSError:
                return
            t = threading.Thread(target=self._pump, args=(conn,), daemon=True)
            self._threads.append(t)
            t.start()

    def _pump(self, conn: socket.socket) -> None:
        with conn:
            try:
                conn.sendall(self.first)
                while not self._done.is_set():
                    if self.limit is None or self.sent < self.limit:
                        conn.sendall(self.chunk)
                        self.sent += len(self.chunk)
                    self._done.wait(self.pause_s)
            except OSError:
                pass

    def __enter__(self) -> JunkServer:
        self._threads[0].start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._done.set()
        for t in list(self._threads):
            t.join(5)
        self._srv.close()


def random_junk(n: int, seed: int = 3) -> bytes:
    """``n`` seeded random bytes, 0x02 replaced by 0x03."""
    return bytes(b if b != 2 else 3 for b in random.Random(seed).randbytes(n))


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--megabytes", type=float, default=70.0, help="junk sent in all (MiB)")
    parser.add_argument("--duration", type=float, default=6.0, help="s of status to print")
    parser.add_argument(
        "--rate", type=float, default=None, help="MiB/s (default: as fast as serve reads)"
    )
    parser.add_argument(
        "--never-ending",
        action="store_true",
        help="one STX, then printable bytes only: a CoLa-A frame that never ends",
    )
    parser.add_argument("--json", action="store_true", help="one JSON object per status")


def run(args: argparse.Namespace) -> int:
    import zenoh

    from service import schema
    from service.cli.demo import free_port
    from service.zenoh_config import ZenohSettings, open_session

    if not (args.megabytes >= 0 and 0 < args.duration <= 3600):
        raise ConfigError("--megabytes must be >= 0 and --duration 0..3600 s")
    if args.rate is not None and not args.rate > 0:
        raise ConfigError("--rate must be a positive number of MiB/s")
    pause = 0.0 if args.rate is None else CHUNK / (args.rate * 2**20)
    chunk = b"1" * CHUNK if args.never_ending else random_junk(CHUNK)
    first = b"\x02sRA " if args.never_ending else b""
    limit = int(args.megabytes * 2**20)
    with JunkServer(chunk, pause, first, limit) as srv, tempfile.TemporaryFile() as serve_err:
        ep = f"tcp/127.0.0.1:{free_port()}"
        argv = ["serve", "--sensor", srv.url, "--name", "junk", "--listen", ep]
        spawned = time.monotonic()
        serve = spawn_scanseg(argv, stdout=subprocess.DEVNULL, stderr=serve_err)
        try:
            wait_serve_ready(serve, serve_err, spawned, "bench junk")
        except BaseException:
            stop_process(serve)
            raise
        t0 = time.monotonic()
        session = open_session(ZenohSettings(connect=(ep,)), "echo")
        lock = threading.Lock()

        def on_status(sample: Any) -> None:
            st = schema.unpack_status(sample.payload.to_bytes())
            src = st.source
            row = {
                "t_s": round(time.monotonic() - t0, 2),
                "junk_sent_bytes": srv.sent,
                "state": st.state,
                "garbage_bytes": src.get("garbage_bytes"),
                "unframed_bytes": src.get("unframed_bytes"),
                "corrupt_telegrams": src.get("corrupt_telegrams"),
                "timeouts": src.get("timeouts"),
                "reconnects": st.reconnects,
                "error": st.error,
            }
            with lock:
                if args.json:
                    print(json.dumps(row), flush=True)
                else:
                    print(
                        f"{row['t_s']:6.2f} s  sent {srv.sent / 2**20:6.1f} MiB  "
                        f"{st.state:<11} garbage {(row['garbage_bytes'] or 0) / 2**20:6.1f} MiB"
                        f"  unframed {row['unframed_bytes']}  corrupt {row['corrupt_telegrams']}"
                        f"  timeouts {row['timeouts']}  reconnects {st.reconnects}  "
                        f"error {st.error}",
                        flush=True,
                    )

        sub = session.declare_subscriber("scanseg/junk/status", zenoh.handlers.Callback(on_status))
        try:
            time.sleep(args.duration)
        finally:
            stop_process(serve)
            sub.undeclare()
            session.close()
    return 0
