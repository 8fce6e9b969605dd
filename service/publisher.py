"""The zenoh side of one sensor: publishers, the liveliness token and the config queryable.

Keys under ``prefix`` (see :mod:`service.schema`): ``scan`` (priority DATA), ``lines`` (express,
DATA_HIGH), ``status``; every publisher uses congestion control DROP, so a slow or frozen
subscriber never blocks a ``put`` (a BLOCK publisher would stall 5 s behind it). ``alive`` is a
liveliness token held while the publisher is open. ``config`` is a queryable served from its own
thread (a channel; no zenoh calls in zenoh's callbacks): a query without payload gets the config
as a msgpack map (``?key=NAME`` for one entry); a query with a msgpack map payload writes those
entries, only when writes are allowed, after validation, and gets the new config; errors are
answered with ``reply_err`` and a one-line text.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable, Mapping
from typing import Any

import msgpack
import zenoh

from scanseg.errors import ConfigError
from service import schema

log = logging.getLogger(__name__)

#: validator for a writable config entry: returns the value to store or raises ConfigError
Validator = Callable[[Any], Any]


class ConfigStore:
    """A sensor's settings as served on ``<prefix>/config``: thread-safe, with a few writable
    entries, each with a validator, and listeners told about accepted writes."""

    def __init__(
        self, values: Mapping[str, Any], writable: Mapping[str, Validator] | None = None
    ) -> None:
        self._lock = threading.Lock()
        self._values = dict(values)
        self._writable = dict(writable or {})
        self._listeners: list[Callable[[dict[str, Any]], None]] = []

    def snapshot(self) -> dict[str, Any]:
        with self._lock:
            return dict(self._values)

    def get(self, key: str) -> Any:
        with self._lock:
            return self._values[key]

    def on_change(self, listener: Callable[[dict[str, Any]], None]) -> None:
        """``listener(changes)`` runs (in the writer's thread) after each accepted write."""
        self._listeners.append(listener)

    def update(self, changes: Mapping[str, Any]) -> dict[str, Any]:
        """Validate every entry, then apply all of them (or none); returns the new config."""
        if not isinstance(changes, Mapping) or not changes:
            raise ConfigError("a config write is a non-empty map of NAME: VALUE")
        clean: dict[str, Any] = {}
        for key, value in changes.items():
            if key not in self._writable:
                with self._lock:
                    known = key in self._values
                what = "is read-only" if known else "is not a config entry"
                raise ConfigError(
                    f"{key!r} {what}; writable: {', '.join(self._writable) or 'none'}"
                )
            clean[key] = self._writable[key](value)
        with self._lock:
            self._values.update(clean)
            new = dict(self._values)
        for listener in self._listeners:
            listener(clean)
        return new


class SensorPublisher:
    """Declares everything of one sensor on a shared session; :meth:`close` undeclares it."""

    def __init__(
        self,
        session: zenoh.Session,
        prefix: str,
        config: ConfigStore,
        *,
        allow_config_writes: bool = False,
    ) -> None:
        self.prefix = schema.validate_prefix(prefix)
        self.config = config
        self.allow_config_writes = allow_config_writes
        self.put_errors = 0
        self._session = session
        mime = zenoh.Encoding(schema.MIME)
        self._config_encoding = mime.with_schema(schema.CONFIG_SCHEMA)

        def declare(kind: str, priority: zenoh.Priority, express: bool = False) -> zenoh.Publisher:
            return session.declare_publisher(
                f"{prefix}/{kind}",
                encoding=mime.with_schema(schema.KINDS[kind].SCHEMA),
                congestion_control=zenoh.CongestionControl.DROP,
                priority=priority,
                express=express,
            )

        self._scan = declare("scan", zenoh.Priority.DATA)
        # whether a subscriber takes scans, kept by zenoh's matching events: asking
        # matching_status per scan cost 0.04 ms after the reader's sleep (py-spy, 541 beams)
        self._scan_matched = False
        self._scan_listener = self._scan.declare_matching_listener(
            zenoh.handlers.Callback(self._on_scan_matching)
        )
        self._scan_matched = bool(self._scan.matching_status.matching)
        self._lines = declare("lines", zenoh.Priority.DATA_HIGH, express=True)
        self._status = declare("status", zenoh.Priority.DATA)
        self._token = session.liveliness().declare_token(f"{prefix}/alive")
        self._queryable = session.declare_queryable(
            f"{prefix}/config", zenoh.handlers.FifoChannel(16)
        )
        self._thread = threading.Thread(
            target=self._serve_config, name=f"config {prefix}", daemon=True
        )
        self._thread.start()
        self._closed = False

    # -- publishing (any thread; DROP never blocks) --------------------------------------------

    def _put(self, pub: zenoh.Publisher, payload: bytes) -> bool:
        try:
            pub.put(payload)
        except zenoh.ZError as exc:
            self.put_errors += 1
            if self.put_errors == 1 or self.put_errors % 1000 == 0:
                log.warning("%s: put failed (%d so far): %s", self.prefix, self.put_errors, exc)
            return False
        return True

    def scan_wanted(self) -> bool:
        """Whether a subscriber matches ``<prefix>/scan``, as zenoh last said (an attribute
        read): a scan nobody takes is not packed (pack and put took 0.04 ms p50 a scan in the
        daemon)."""
        return self._scan_matched

    def _on_scan_matching(self, status: zenoh.MatchingStatus) -> None:  # a zenoh thread
        self._scan_matched = bool(status.matching)

    def put_scan(self, msg: schema.ScanMsg | bytes) -> bool:
        """Publish a scan message (or its msgpack bytes, see :meth:`schema.ScanMsg.pack`)."""
        return self._put(self._scan, msg if isinstance(msg, bytes) else msg.to_msgpack())

    def put_lines(self, msg: schema.LinesMsg | bytes) -> bool:
        """Publish a lines message (or its msgpack bytes, see :meth:`schema.LinesMsg.pack`)."""
        return self._put(self._lines, msg if isinstance(msg, bytes) else msg.to_msgpack())

    def put_status(self, msg: schema.StatusMsg) -> bool:
        return self._put(self._status, msg.to_msgpack())

    # -- config queryable ----------------------------------------------------------------------

    def _serve_config(self) -> None:
        try:
            for query in self._queryable.handler:  # ends when the queryable or session closes
                with query:
                    self._answer(query)
        except zenoh.ZError as exc:  # the session closed under us
            log.debug("%s: config queryable ended: %s", self.prefix, exc)

    def _answer(self, query: zenoh.Query) -> None:
        key = f"{self.prefix}/config"
        try:
            body = self._handle(query)
        except ConfigError as exc:
            query.reply_err(str(exc), encoding=zenoh.Encoding.TEXT_PLAIN)
            return
        except Exception as exc:  # never let a bad query kill the thread
            log.exception("%s: config query failed", self.prefix)
            query.reply_err(f"internal error: {exc}", encoding=zenoh.Encoding.TEXT_PLAIN)
            return
        query.reply(key, msgpack.packb(body, use_bin_type=True), encoding=self._config_encoding)

    def _handle(self, query: zenoh.Query) -> dict[str, Any]:
        name = query.parameters.get("key")
        if query.payload is not None:
            if not self.allow_config_writes:
                raise ConfigError(
                    "config writes are disabled (start serve with --allow-config-writes)"
                )
            try:
                changes = msgpack.unpackb(query.payload.to_bytes(), raw=False)
            except (msgpack.UnpackException, ValueError, TypeError) as exc:
                raise ConfigError(f"a config write must be a msgpack map: {exc}") from exc
            values = self.config.update(changes)
            log.info("%s: config written: %s", self.prefix, sorted(changes))
        else:
            values = self.config.snapshot()
        if name is None:
            return values
        if name not in values:
            raise ConfigError(f"unknown config entry {name!r}; known: {', '.join(sorted(values))}")
        return {name: values[name]}

    # -- lifetime ------------------------------------------------------------------------------

    def close(self, timeout: float = 1.0) -> None:
        """Undeclare the token (subscribers see ``alive`` vanish), queryable and publishers."""
        if self._closed:
            return
        self._closed = True
        entities = (self._token, self._queryable, self._scan_listener, self._scan)
        for entity in (*entities, self._lines, self._status):
            try:
                entity.undeclare()
            except zenoh.ZError as exc:
                log.debug("%s: undeclare: %s", self.prefix, exc)
        self._thread.join(timeout)
