"""A "sensor" on 127.0.0.1 that answers only junk: every connection gets ``first`` once, then
``chunk`` (bytes without 0x02, so never a frame start) again and again, ``pause_s`` apart, until
the server closes. ``first=b"\x02sRA "`` and a printable ``chunk`` make a frame that never
ends."""

from __future__ import annotations

import socket
import threading
import time


class JunkServer:
    def __init__(self, chunk: bytes, pause_s: float, first: bytes = b"") -> None:
        assert 2 not in chunk
        self.chunk = chunk
        self.first = first
        self.pause_s = pause_s
        self._srv = socket.create_server(("127.0.0.1", 0))
        self._srv.settimeout(0.2)
        self._done = threading.Event()
        self._thread = threading.Thread(target=self._serve, daemon=True)

    @property
    def url(self) -> str:
        return f"tcp://127.0.0.1:{self._srv.getsockname()[1]}"

    def _serve(self) -> None:
        while not self._done.is_set():
            try:
                conn, _ = self._srv.accept()
            except TimeoutError:
                continue
            with conn:
                try:
                    conn.sendall(self.first)
                    while not self._done.is_set():
                        conn.sendall(self.chunk)
                        time.sleep(self.pause_s)
                except OSError:
                    pass

    def __enter__(self) -> JunkServer:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._done.set()
        self._thread.join(5)
        self._srv.close()
