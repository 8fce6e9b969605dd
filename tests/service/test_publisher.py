"""The zenoh side of a sensor: QoS of the publishers, liveliness, the config queryable."""

from __future__ import annotations

import time

import msgpack
import pytest
import zenoh

from scanseg.errors import ConfigError
from service.publisher import ConfigStore, SensorPublisher

from .conftest import Collector, wait_matching


def _store() -> ConfigStore:
    def method(v: object) -> str:
        if v not in ("hybrid", "split"):
            raise ConfigError(f"method {v!r} unknown")
        return str(v)

    return ConfigStore({"name": "front", "step_deg": 1.0, "method": "hybrid"}, {"method": method})


def _get(session: zenoh.Session, selector: str, payload: bytes | None = None) -> list:
    deadline = time.monotonic() + 10.0
    while True:  # a fresh client may not know the queryable yet: then no one answers
        replies = list(session.get(selector, payload=payload, timeout=5.0))
        if replies or time.monotonic() > deadline:
            break
        time.sleep(0.05)
    assert len(replies) == 1, replies
    r = replies[0]
    if r.ok is not None:
        return ["ok", msgpack.unpackb(r.ok.payload.to_bytes()), str(r.ok.encoding)]
    return ["err", r.err.payload.to_string()]


def test_config_queryable_answers_and_refuses_writes(daemon_session, client_factory):
    session, ep = daemon_session
    pub = SensorPublisher(session, "scanseg/front", _store())
    try:
        client = client_factory(ep)
        kind, body, enc = _get(client, "scanseg/front/config")
        assert kind == "ok" and body == {"name": "front", "step_deg": 1.0, "method": "hybrid"}
        assert enc == "application/msgpack;scanseg.config.v1"
        assert _get(client, "scanseg/front/config?key=step_deg")[1] == {"step_deg": 1.0}
        kind, text = _get(client, "scanseg/front/config?key=nope")
        assert kind == "err" and "unknown config entry 'nope'" in text
        kind, text = _get(client, "scanseg/front/config", msgpack.packb({"method": "split"}))
        assert kind == "err" and "--allow-config-writes" in text
        assert pub.config.get("method") == "hybrid"
    finally:
        pub.close()


def test_config_writes_when_allowed_are_validated(daemon_session, client_factory):
    session, ep = daemon_session
    store = _store()
    seen: list[dict] = []
    store.on_change(seen.append)
    pub = SensorPublisher(session, "scanseg/front", store, allow_config_writes=True)
    try:
        client = client_factory(ep)
        kind, body, _ = _get(client, "scanseg/front/config", msgpack.packb({"method": "split"}))
        assert kind == "ok" and body["method"] == "split" and seen == [{"method": "split"}]
        for bad, why in [
            ({"method": "nope"}, "unknown"),
            ({"step_deg": 0.5}, "read-only"),
            ({"colour": 1}, "not a config entry"),
            ({}, "non-empty map"),
        ]:
            kind, text = _get(client, "scanseg/front/config", msgpack.packb(bad))
            assert kind == "err" and why in text, (bad, text)
        kind, text = _get(client, "scanseg/front/config", b"\xc1")
        assert kind == "err" and "msgpack" in text
        assert store.snapshot()["method"] == "split" and len(seen) == 1
    finally:
        pub.close()


def test_liveliness_token_appears_and_vanishes(daemon_session, client_factory):
    session, ep = daemon_session
    client = client_factory(ep)
    col = Collector()
    client.liveliness().declare_subscriber(
        "scanseg/**", zenoh.handlers.Callback(col.on_alive), history=True
    )
    pub = SensorPublisher(session, "scanseg/front", _store())
    assert col.wait_for(lambda c: ("scanseg/front/alive", "up") in c.alive)
    alive = [str(r.ok.key_expr) for r in client.liveliness().get("scanseg/**", timeout=5) if r.ok]
    assert alive == ["scanseg/front/alive"]
    pub.close()
    assert col.wait_for(lambda c: ("scanseg/front/alive", "down") in c.alive)
    assert not pub._thread.is_alive()  # the queryable thread ended with the queryable


def test_publishers_use_drop_and_their_priorities(daemon_session, client_factory):
    session, ep = daemon_session
    client = client_factory(ep)
    got: list[zenoh.Sample] = []
    client.declare_subscriber("scanseg/front/*", zenoh.handlers.Callback(got.append))
    pub = SensorPublisher(session, "scanseg/front", _store())
    try:
        wait_matching(pub._lines)
        wait_matching(pub._scan)
        pub._lines.put(b"\x80")
        pub._scan.put(b"\x80")
        col = Collector()
        col.samples = got  # reuse the waiting helper on the raw samples
        assert col.wait_for(lambda c: len(c.samples) >= 2)
        by_key = {str(s.key_expr).rsplit("/", 1)[-1]: s for s in got}
        assert by_key["lines"].priority == zenoh.Priority.DATA_HIGH
        assert by_key["lines"].express is True
        assert by_key["scan"].priority == zenoh.Priority.DATA
        for s in by_key.values():
            assert s.congestion_control == zenoh.CongestionControl.DROP
        assert str(by_key["lines"].encoding) == "application/msgpack;scanseg.lines.v1"
    finally:
        pub.close()


def test_bad_prefix_is_a_config_error(daemon_session):
    session, _ = daemon_session
    with pytest.raises(ConfigError):
        SensorPublisher(session, "scanseg/*/x", _store())
