"""One zenoh session configuration from ``--zenoh-config FILE`` or ``--mode/--connect/--listen``.

A file (JSON5) is passed to zenoh untouched: routers, TLS and access control are the user's. Without
one, the flags build a config with multicast scouting off, ``scouting/delay`` 0 (start in any
order: a peer whose endpoint is not up yet keeps retrying in the background) and an explicit
``listen/endpoints`` (zenoh's default would listen on every interface). ``serve`` listens on
:data:`DEFAULT_ENDPOINT` unless told otherwise; ``echo`` connects there.

``serve`` also gets :data:`TX_QUEUE_BATCHES` batches in zenoh's transmit queues of the
priorities it publishes on (zenoh's default is 2). A DROP publisher drops a message when no
batch is free within ``wait_before_drop`` (1 ms): with 2 batches, a writer thread kept off the
CPU for 100 ms (a busy host) lost 74 lines messages in 40 s, silently; with 16, none. A frozen
subscriber still costs each put at most that 1 ms once the queue is full.

``serve`` sends over its links only, without zenoh's shared memory (:data:`SERVE_SHM_KEY`): with
it, the first message of 3072 bytes or more to a subscriber on the same host (a 1081-beam scan,
a lines message of a cluttered room) maps a pool into the daemon while it streams, with two
watchdog threads. Measured (`bench pipeline`, 1081 beams, three runs each in turn): RSS 195.7
against 168.7 MB, CPU 4.05 against 3.65 % of a core, over p50 and p99 alike.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Literal

import zenoh

from scanseg.errors import ConfigError, ScansegError

DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"
MODES = ("peer", "client", "router")

Role = Literal["serve", "echo"]

#: batches per transmit queue (priorities DATA_HIGH and DATA) in serve's config; each lines
#: message is express (a batch of its own), so 16 ride out a writer stalled for 320 ms at 50 Hz
TX_QUEUE_BATCHES = 16
TX_QUEUE_KEYS = ("transport/link/tx/queue/size/data_high", "transport/link/tx/queue/size/data")
#: turned off in serve's config (see the module docstring); ``extra`` may turn it back on
SERVE_SHM_KEY = "transport/shared_memory/enabled"


@dataclass(frozen=True)
class ZenohSettings:
    """What a session is opened with: a JSON5 ``file`` (used as is) or mode and endpoints.

    ``listen`` / ``connect`` of ``None`` mean "the role's default"; ``extra`` maps further
    zenoh config keys (e.g. ``"transport/link/tx/lease"``) to JSON-serialisable values.
    """

    file: str | None = None
    mode: str | None = None
    connect: tuple[str, ...] | None = None
    listen: tuple[str, ...] | None = None
    multicast: bool = False
    extra: Mapping[str, Any] = field(default_factory=dict)

    def describe(self, role: Role) -> str:
        """A one-line summary for logs."""
        if self.file:
            return f"zenoh config {self.file}"
        listen, connect = self.endpoints(role)
        return f"zenoh mode={self.mode or 'peer'} listen={list(listen)} connect={list(connect)}"

    def endpoints(self, role: Role) -> tuple[tuple[str, ...], tuple[str, ...]]:
        """``(listen, connect)`` after the role's defaults."""
        if role == "serve":
            listen = self.listen if self.listen is not None else (DEFAULT_ENDPOINT,)
            connect = self.connect or ()
        else:
            listen = self.listen or ()
            # a subscriber next to a daemon that listens on the default endpoint
            default = () if (self.listen or self.mode == "router") else (DEFAULT_ENDPOINT,)
            connect = self.connect if self.connect is not None else default
        return tuple(listen), tuple(connect)


def build_config(settings: ZenohSettings, role: Role) -> zenoh.Config:
    """The ``zenoh.Config`` for ``settings``; raises :class:`ConfigError` on bad input."""
    if settings.file is not None:
        if settings.mode is not None or settings.connect or settings.listen:
            raise ConfigError(
                "--zenoh-config cannot be combined with --mode/--connect/--listen: "
                "put those into the zenoh config file"
            )
        if not os.path.isfile(settings.file):
            raise ConfigError(f"zenoh config {settings.file}: no such file")
        try:
            return zenoh.Config.from_file(settings.file)
        except zenoh.ZError as exc:
            raise ConfigError(f"zenoh config {settings.file}: {exc}") from exc
    mode = settings.mode or "peer"
    if mode not in MODES:
        raise ConfigError(f"zenoh mode {mode!r}: use one of {', '.join(MODES)}")
    listen, connect = settings.endpoints(role)
    for ep in (*listen, *connect):
        proto, sep, rest = ep.partition("/")
        if not sep or not proto or not rest:
            raise ConfigError(
                f"zenoh endpoint {ep!r}: expected PROTO/ADDRESS, e.g. {DEFAULT_ENDPOINT}"
            )
    if mode == "client" and not connect:
        raise ConfigError("zenoh mode client needs --connect ENDPOINT (a router or a peer)")
    conf = zenoh.Config()
    try:
        conf.insert_json5("mode", json.dumps(mode))
        conf.insert_json5("listen/endpoints", json.dumps(list(listen)))
        conf.insert_json5("connect/endpoints", json.dumps(list(connect)))
        conf.insert_json5("scouting/multicast/enabled", json.dumps(bool(settings.multicast)))
        conf.insert_json5("scouting/delay", json.dumps(0))
        if role == "serve":
            for key in TX_QUEUE_KEYS:
                conf.insert_json5(key, json.dumps(TX_QUEUE_BATCHES))
            conf.insert_json5(SERVE_SHM_KEY, "false")
        for key, value in settings.extra.items():
            conf.insert_json5(key, json.dumps(value))
    except zenoh.ZError as exc:
        raise ConfigError(f"zenoh config: {exc}") from exc
    return conf


def open_session(settings: ZenohSettings, role: Role) -> zenoh.Session:
    """Open the one session of a process. Bad settings raise :class:`ConfigError` (exit status
    2); a session zenoh cannot open (the listen port is taken, a TLS file is unreadable) raises
    :class:`ZenohOpenError` (exit status 1)."""
    conf = build_config(settings, role)
    try:
        return zenoh.open(conf)
    except zenoh.ZError as exc:
        where = settings.describe(role)
        hint = (
            "; is another scanseg serve running? pick another endpoint with --listen"
            if role == "serve" and not settings.file
            else ""
        )
        raise ZenohOpenError(f"cannot open the zenoh session ({where}): {exc}{hint}") from exc


class ZenohOpenError(ScansegError):
    """zenoh could not open the session (a runtime failure, not bad usage)."""


def add_zenoh_arguments(parser: Any, role: Role) -> None:
    """The standard flags: ``--zenoh-config``, ``--mode``, ``--connect`` and ``--listen``.

    Every default is ``None`` so that a layer below the flags (a TOML file) can fill it in.
    """
    default = "listens on" if role == "serve" else "connects to"
    parser.add_argument(
        "--zenoh-config",
        metavar="FILE",
        help="zenoh JSON5 config file, used as is (routers, TLS, access control)",
    )
    parser.add_argument("--mode", choices=MODES, help="zenoh mode (default peer)")
    parser.add_argument(
        "--connect",
        metavar="EP",
        action="append",
        help="zenoh endpoint to connect to, e.g. tcp/10.0.0.2:7447 (repeatable)",
    )
    parser.add_argument(
        "--listen",
        metavar="EP",
        action="append",
        help=f"zenoh endpoint to listen on (repeatable; by default {role} {default} "
        f"{DEFAULT_ENDPOINT})",
    )


def settings_from_args(args: Any, fallback: ZenohSettings | None = None) -> ZenohSettings:
    """Flags (and ``SCANSEG_*`` variables, already in ``args``) over ``fallback`` (the file)."""
    fb = fallback or ZenohSettings()
    file = getattr(args, "zenoh_config", None)
    mode = getattr(args, "mode", None)
    connect = getattr(args, "connect", None)
    listen = getattr(args, "listen", None)
    flagged = file is not None or mode is not None or connect is not None or listen is not None
    if flagged and file is None and fb.file is not None:
        fb = ZenohSettings(multicast=fb.multicast, extra=fb.extra)  # flags replace the file's file
    if file is not None:
        fb = ZenohSettings(extra=fb.extra)  # a file on the command line replaces all the rest
    return ZenohSettings(
        file=file if file is not None else fb.file,
        mode=mode if mode is not None else fb.mode,
        connect=tuple(connect) if connect is not None else fb.connect,
        listen=tuple(listen) if listen is not None else fb.listen,
        multicast=fb.multicast,
        extra=fb.extra,
    )
