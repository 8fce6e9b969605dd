"""The Foxglove outputs as the app sees them: websocket channels and messages, MCAP files.

Payloads are protobuf; the small wire-format walker below (not the SDK) reads them back. MCAP
files are parsed record by record from the format specification (magic, footer, summary,
chunks), not with the SDK that wrote them.
"""

from __future__ import annotations

import contextlib
import json
import struct
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from websockets.sync.client import connect

from driver.captures.mcap import protobuf_fields
from driver.scan import Scan
from scanseg.errors import ConfigError
from segmenter.line import Line
from service.foxglove import SUBPROTOCOL, FoxgloveOutput, McapRecorder
from service.output import Output
from tests.service.helpers import make_test_line, make_test_scan

MCAP_MAGIC = b"\x89MCAP0\r\n"


def make_scan(seq: int = 0, n: int = 271) -> Scan:
    return make_test_scan(
        n,
        seed=seq,
        nan_every=11,
        intensities=False,
        stamp=1_700_000_000.125 + 0.02 * seq,
        scan_time=1_700_000_000.1 + 0.02 * seq,
        device_time_us=1000 + 20_000 * seq,
        scan_counter=seq,
        telegram_counter=seq,
        seq=seq,
    )


def make_line(start: tuple[float, float], end: tuple[float, float]) -> Line:
    return make_test_line(start, end, n_inliers=5)


LINES = [make_line((1.25, -0.5), (3.5, 2.75)), make_line((-2.0, 4.0), (-2.5, -4.0))]


# --- protobuf wire format ---------------------------------------------------------------------


def pb_fields(data: bytes) -> list[tuple[int, int, Any]]:
    """``(field number, wire type, value)`` of one message; raises ValueError if not protobuf."""
    return [
        (f, w, bytes(v) if w in (1, 2, 5) else v) for f, w, v in protobuf_fields(memoryview(data))
    ]


def pb_doubles(data: bytes) -> list[float]:
    """Every fixed64 field, depth first, trying each length-delimited field as a message."""
    values: list[float] = []
    for _, wire, value in pb_fields(data):
        if wire == 1:
            values.append(struct.unpack("<d", value)[0])
        elif wire == 2:
            with contextlib.suppress(ValueError, IndexError):  # a string or packed array
                values.extend(pb_doubles(value))
    return values


def check_laserscan_payload(payload: bytes, scan: Scan, frame_id: str) -> None:
    fields = pb_fields(payload)
    strings = [v for _, w, v in fields if w == 2]
    assert frame_id.encode() in strings
    packed = [np.frombuffer(v, "<f8") for v in strings if len(v) == 8 * scan.n_beams]
    assert len(packed) == 1, "one packed double array of the beam count (the ranges)"
    np.testing.assert_array_equal(packed[0], scan.ranges.astype(np.float64))
    doubles = [struct.unpack("<d", v)[0] for _, w, v in fields if w == 1]
    assert doubles[:2] == pytest.approx([scan.angle_min, scan.angle_max])


def check_lines_payload(payload: bytes, frame_id: str) -> None:
    assert frame_id.encode() in payload and b"lines" in payload
    d = pb_doubles(payload)
    want = [1.25, -0.5, 3.5, 2.75, -2.0, 4.0, -2.5, -4.0]  # x, y per point (z = 0 is omitted)
    assert any(d[i : i + len(want)] == want for i in range(len(d))), d


# --- websocket server -------------------------------------------------------------------------


def test_websocket_client_sees_channels_and_messages() -> None:
    scan = make_scan(1)
    with FoxgloveOutput(port=0, frame_id="lms") as output:
        assert isinstance(output, Output)
        assert output.port > 0 and output.url == f"ws://127.0.0.1:{output.port}"
        with connect(output.url, subprotocols=[SUBPROTOCOL], open_timeout=10) as ws:
            assert ws.subprotocol == SUBPROTOCOL
            info = json.loads(ws.recv(timeout=10))
            assert info["op"] == "serverInfo" and info["name"] == "scanseg"
            channels: dict[str, dict[str, Any]] = {}
            while len(channels) < 2:
                msg = json.loads(ws.recv(timeout=10))
                if msg["op"] == "advertise":
                    channels.update({c["topic"]: c for c in msg["channels"]})
            assert channels["/scan"]["schemaName"] == "foxglove.LaserScan"
            assert channels["/lines"]["schemaName"] == "foxglove.SceneUpdate"
            assert {c["encoding"] for c in channels.values()} == {"protobuf"}
            subs = {1: "/scan", 2: "/lines"}
            ws.send(
                json.dumps(
                    {
                        "op": "subscribe",
                        "subscriptions": [
                            {"id": i, "channelId": channels[t]["id"]} for i, t in subs.items()
                        ],
                    }
                )
            )
            got: dict[str, tuple[int, bytes]] = {}
            deadline = time.monotonic() + 15
            while len(got) < 2 and time.monotonic() < deadline:
                output.publish(scan, LINES, 1)  # until the subscription has reached the server
                try:
                    frame = ws.recv(timeout=0.2)
                except TimeoutError:
                    continue
                while True:
                    if isinstance(frame, bytes) and frame[0] == 0x01:  # messageData
                        sub_id, log_time = struct.unpack_from("<IQ", frame, 1)
                        got.setdefault(subs[sub_id], (log_time, frame[13:]))
                    try:
                        frame = ws.recv(timeout=0)
                    except TimeoutError:
                        break
    assert set(got) == {"/scan", "/lines"}
    for log_time, _ in got.values():
        assert log_time == round(scan.stamp * 1e9)
    check_laserscan_payload(got["/scan"][1], scan, "lms")
    check_lines_payload(got["/lines"][1], "lms")


def test_server_port_and_close() -> None:
    output = FoxgloveOutput()
    output.close()
    output.close()  # idempotent
    with pytest.raises(RuntimeError):
        output.publish(make_scan(), [], 0)
    with pytest.raises(ConfigError):
        FoxgloveOutput(port=70000)
    with pytest.raises(ConfigError):
        FoxgloveOutput(frame_id="")


# --- MCAP -------------------------------------------------------------------------------------


def _records(data: bytes, start: int, end: int) -> list[tuple[int, bytes]]:
    out, pos = [], start
    while pos < end:
        op, n = struct.unpack_from("<BQ", data, pos)
        out.append((op, data[pos + 9 : pos + 9 + n]))
        pos += 9 + n
    assert pos == end
    return out


def _string(body: bytes, pos: int) -> tuple[str, int]:
    (n,) = struct.unpack_from("<I", body, pos)
    return body[pos + 4 : pos + 4 + n].decode(), pos + 4 + n


def read_mcap(path: Path) -> dict[str, Any]:
    """Channels (id -> (topic, schema name)), statistics and, from uncompressed chunks, messages."""
    data = path.read_bytes()
    assert data[:8] == MCAP_MAGIC and data[-8:] == MCAP_MAGIC
    footer_at = len(data) - 8 - (9 + 20)
    op, n = struct.unpack_from("<BQ", data, footer_at)
    assert (op, n) == (0x02, 20)  # Footer
    summary_start, summary_offset_start, _ = struct.unpack_from("<QQI", data, footer_at + 9)
    assert summary_start > 0
    summary_end = summary_offset_start or footer_at
    schemas: dict[int, str] = {}
    channels: dict[int, tuple[str, int]] = {}
    stats: dict[str, Any] = {}
    for op, body in _records(data, summary_start, summary_end):
        if op == 0x03:  # Schema
            (sid,) = struct.unpack_from("<H", body)
            schemas[sid], _ = _string(body, 2)
        elif op == 0x04:  # Channel
            cid, sid = struct.unpack_from("<HH", body)
            topic, pos = _string(body, 4)
            encoding, _ = _string(body, pos)
            assert encoding == "protobuf"
            channels[cid] = (topic, sid)
        elif op == 0x0B:  # Statistics
            (stats["message_count"],) = struct.unpack_from("<Q", body)
            (stats["chunk_count"],) = struct.unpack_from("<I", body, 8 + 2 + 4 + 4 + 4)
            (m,) = struct.unpack_from("<I", body, 42)
            stats["per_channel"] = {
                cid: count
                for cid, count in (
                    struct.unpack_from("<HQ", body, 46 + 10 * i) for i in range(m // 10)
                )
            }
    messages: list[tuple[str, int, bytes]] = []
    data_end = summary_start
    # the data section: header first, then chunks (and others) up to the summary
    for op, body in _records(data, 8, data_end):
        if op != 0x06:  # Chunk
            continue
        compression, pos = _string(body, 8 + 8 + 8 + 4)
        (size,) = struct.unpack_from("<Q", body, pos)
        if compression:
            continue
        inner = body[pos + 8 : pos + 8 + size]
        for iop, ibody in _records(inner, 0, len(inner)):
            if iop == 0x05:  # Message
                cid, _, log_time, _ = struct.unpack_from("<HIQQ", ibody)
                messages.append((channels[cid][0], log_time, ibody[22:]))
    topics = {cid: (t, schemas[sid]) for cid, (t, sid) in channels.items()}
    return {"channels": topics, "stats": stats, "messages": messages}


def test_mcap_record_has_channels_and_messages(tmp_path: Path) -> None:
    path = tmp_path / "scans.mcap"
    with McapRecorder(path) as rec:  # default: zstd chunks
        for i in range(5):
            rec.publish(make_scan(i), LINES)
    assert rec.count == 5
    mcap = read_mcap(path)
    assert sorted(mcap["channels"].values()) == [
        ("/lines", "foxglove.SceneUpdate"),
        ("/scan", "foxglove.LaserScan"),
    ]
    assert mcap["stats"]["message_count"] == 10
    assert sorted(mcap["stats"]["per_channel"].values()) == [5, 5]
    assert mcap["stats"]["chunk_count"] >= 1


def test_mcap_messages_read_back(tmp_path: Path) -> None:
    path = tmp_path / "plain.mcap"
    scans = [make_scan(i) for i in range(3)]
    with McapRecorder(path, frame_id="laser_link", compression=None) as rec:
        for i, scan in enumerate(scans):
            rec.publish(scan, LINES, i)
    mcap = read_mcap(path)
    by_topic: dict[str, list[tuple[int, bytes]]] = {"/scan": [], "/lines": []}
    for topic, log_time, payload in mcap["messages"]:
        by_topic[topic].append((log_time, payload))
    assert [t for t, _ in by_topic["/scan"]] == [round(s.stamp * 1e9) for s in scans]
    for scan, (_, payload) in zip(scans, by_topic["/scan"], strict=True):
        check_laserscan_payload(payload, scan, "laser_link")
    assert len(by_topic["/lines"]) == 3
    check_lines_payload(by_topic["/lines"][0][1], "laser_link")


def test_mcap_refuses_to_overwrite(tmp_path: Path) -> None:
    path = tmp_path / "x.mcap"
    path.write_bytes(b"keep me")
    with pytest.raises(ConfigError, match="exists"):
        McapRecorder(path)
    assert path.read_bytes() == b"keep me"
    with pytest.raises(ConfigError, match="compression"):
        McapRecorder(tmp_path / "y.mcap", compression="gzip")
    with pytest.raises(ConfigError, match="cannot write"):
        McapRecorder(tmp_path / "no" / "such" / "dir.mcap")
