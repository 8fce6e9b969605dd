"""The ROS 2 output as an rmw_zenoh subscriber sees it: keys, tokens, attachment, CDR content.

The CDR is decoded with the small reader below (written from the OMG CDR rules and the message
definitions), not with rosbags, so a serializer mistake cannot hide behind its own decoder.
"""

from __future__ import annotations

import hashlib
import math
import struct
import time
from typing import Any

import numpy as np
import pytest
import zenoh

from driver.scan import Scan
from scanseg.errors import ConfigError, ScansegError
from segmenter.line import Line
from service.ros2 import Ros2Config, Ros2Encoder, Ros2Output, resolve_topic, split_stamp
from tests.service.helpers import make_test_line, make_test_scan

# Published type hashes (sensor_msgs/msg/LaserScan, visualization_msgs/msg/MarkerArray), the same
# values other rmw_zenoh-compatible code bases hard-code.
LASERSCAN_HASH = "RIHS01_64c191398013af96509d518dac71d5164f9382553fce5c1f8cca5be7924bd828"
MARKERARRAY_HASH = "RIHS01_86cb8800b6fb05b5eff1abd7a56f62a5641d3ae9a1c29e78e67e704f1d067dcf"
LASERSCAN_DDS = "sensor_msgs::msg::dds_::LaserScan_"
MARKERARRAY_DDS = "visualization_msgs::msg::dds_::MarkerArray_"


# --- an independent little-endian CDR reader -----------------------------------------------


class CdrReader:
    """XCDR1 little endian: 4-byte encapsulation header, primitives aligned to their size
    (counted from the end of the header), strings = uint32 length incl. NUL + bytes + NUL,
    sequences = uint32 count + elements."""

    def __init__(self, data: bytes) -> None:
        assert data[:4] == b"\x00\x01\x00\x00", data[:4].hex()  # CDR_LE, no options
        self.data = data
        self.pos = 4

    def _take(self, fmt: str) -> Any:
        size = struct.calcsize(fmt)
        self.pos += (-(self.pos - 4)) % size
        (value,) = struct.unpack_from(fmt, self.data, self.pos)
        self.pos += size
        return value

    def i32(self) -> int:
        return self._take("<i")

    def u32(self) -> int:
        return self._take("<I")

    def f32(self) -> float:
        return self._take("<f")

    def f64(self) -> float:
        return self._take("<d")

    def u8(self) -> int:
        return self._take("<B")

    def string(self) -> str:
        n = self.u32()
        raw = self.data[self.pos : self.pos + n]
        assert raw[-1:] == b"\x00"
        self.pos += n
        return raw[:-1].decode()

    def f32_seq(self) -> np.ndarray:
        n = self.u32()
        out = np.frombuffer(self.data, dtype="<f4", count=n, offset=self.pos).copy()
        self.pos += 4 * n
        return out

    def u8_seq(self) -> bytes:
        n = self.u32()
        raw = self.data[self.pos : self.pos + n]
        self.pos += n
        return raw

    def header(self) -> dict[str, Any]:
        return {"sec": self.i32(), "nanosec": self.u32(), "frame_id": self.string()}

    def end(self) -> None:
        assert len(self.data) - self.pos < 8, (self.pos, len(self.data))


def decode_laserscan(data: bytes) -> dict[str, Any]:
    r = CdrReader(data)
    msg: dict[str, Any] = {"header": r.header()}
    for name in (
        "angle_min",
        "angle_max",
        "angle_increment",
        "time_increment",
        "scan_time",
        "range_min",
        "range_max",
    ):
        msg[name] = r.f32()
    msg["ranges"] = r.f32_seq()
    msg["intensities"] = r.f32_seq()
    r.end()
    return msg


def decode_marker_array(data: bytes) -> list[dict[str, Any]]:
    r = CdrReader(data)
    markers = []
    for _ in range(r.u32()):
        m: dict[str, Any] = {"header": r.header(), "ns": r.string()}
        m["id"], m["type"], m["action"] = r.i32(), r.i32(), r.i32()
        m["position"] = (r.f64(), r.f64(), r.f64())
        m["orientation"] = (r.f64(), r.f64(), r.f64(), r.f64())
        m["scale"] = (r.f64(), r.f64(), r.f64())
        m["color"] = (r.f32(), r.f32(), r.f32(), r.f32())
        m["lifetime"] = (r.i32(), r.u32())
        m["frame_locked"] = r.u8()
        m["points"] = [(r.f64(), r.f64(), r.f64()) for _ in range(r.u32())]
        m["colors"] = [(r.f32(), r.f32(), r.f32(), r.f32()) for _ in range(r.u32())]
        m["texture_resource"] = r.string()
        r.header()  # texture: sensor_msgs/CompressedImage
        r.string()
        r.u8_seq()
        m["uv_coordinates"] = [(r.f32(), r.f32()) for _ in range(r.u32())]
        m["text"] = r.string()
        m["mesh_resource"] = r.string()
        r.string()  # mesh_file: filename, data
        r.u8_seq()
        m["mesh_use_embedded_materials"] = r.u8()
        markers.append(m)
    r.end()
    return markers


# --- fixtures --------------------------------------------------------------------------------


def make_scan(n: int = 271, intensities: bool = True) -> Scan:
    return make_test_scan(
        n, seed=3, nan_every=13, intensities=intensities, scan_time=1_700_000_000.1034
    )


def make_line(start: tuple[float, float], end: tuple[float, float]) -> Line:
    return make_test_line(start, end, n_inliers=10, covariance=np.eye(2) * 1e-4, rms=0.01)


LINES = [make_line((1.25, -0.5), (3.5, 2.75)), make_line((-2.0, 4.0), (-2.0, -4.0))]


def _collect(
    sub: zenoh.Session, output: Ros2Output, scan: Scan, lines: list[Line], keys: list[str]
) -> dict[str, zenoh.Sample]:
    """Publish (seq 1, 2, ...) until one sample per key has arrived; returns the first ones."""
    got: dict[str, zenoh.Sample] = {}
    subs = [sub.declare_subscriber(k, zenoh.handlers.FifoChannel(64)) for k in keys]
    try:
        deadline = time.monotonic() + 15
        seq = 0
        while len(got) < len(keys) and time.monotonic() < deadline:
            seq += 1
            output.publish(scan, lines, seq)
            time.sleep(0.05)
            for k, s in zip(keys, subs, strict=True):
                while k not in got and (sample := s.try_recv()) is not None:
                    got[k] = sample
    finally:
        for s in subs:
            s.undeclare()
    assert set(got) == set(keys), f"no sample on {set(keys) - set(got)}"
    return got


def _tokens(sub: zenoh.Session, selector: str, want: int) -> list[str]:
    deadline = time.monotonic() + 10
    keys: list[str] = []
    while time.monotonic() < deadline:
        keys = sorted(
            str(r.ok.key_expr) for r in sub.liveliness().get(selector, timeout=2.0) if r.ok
        )
        if len(keys) >= want:
            break
        time.sleep(0.05)
    return keys


# --- over zenoh ------------------------------------------------------------------------------


def test_rmw_zenoh_subscriber_sees_scan_and_lines(sessions: tuple[zenoh.Session, ...]) -> None:
    pub, sub = sessions
    scan = make_scan()
    with Ros2Output(pub, Ros2Config(frame_id="lms_front")) as output:
        scan_key = f"0/scan/{LASERSCAN_DDS}/{LASERSCAN_HASH}"
        lines_key = f"0/lines/{MARKERARRAY_DDS}/{MARKERARRAY_HASH}"
        got = _collect(sub, output, scan, LINES, [scan_key, lines_key])

    # the attachment: int64 seq, int64 time ns, length 16, 16 gid bytes
    gids = []
    for key in (scan_key, lines_key):
        sample = got[key]
        assert str(sample.key_expr) == key
        assert sample.attachment is not None
        att = sample.attachment.to_bytes()
        assert len(att) == 33
        seq, ts_ns, n = struct.unpack_from("<qqB", att)
        assert seq >= 1 and n == 16
        assert abs(ts_ns - time.time_ns()) < 60e9
        gids.append(att[17:])
        # the same bytes through zenoh's own deserializer
        from zenoh.ext import Int64, z_deserialize

        assert z_deserialize(tuple[Int64, Int64, bytes], sample.attachment) == (
            seq,
            ts_ns,
            gids[-1],
        )
    assert gids[0] != gids[1]

    ls = decode_laserscan(got[scan_key].payload.to_bytes())
    sec, nsec = ls["header"]["sec"], ls["header"]["nanosec"]
    # a float64 epoch time resolves 2**-22 s (238 ns) at 1.7e9 s
    assert sec == 1_700_000_000 and abs(nsec - 103_400_000) <= 240
    assert ls["header"]["frame_id"] == "lms_front"
    assert ls["angle_min"] == pytest.approx(scan.angle_min, abs=1e-6)
    assert ls["angle_max"] == pytest.approx(scan.angle_max, abs=1e-6)
    assert ls["angle_max"] == pytest.approx(3 * math.pi / 4, abs=1e-6)
    assert ls["angle_increment"] == pytest.approx(scan.angle_increment, rel=1e-6)
    assert ls["time_increment"] == pytest.approx(1 / 50 / 360, rel=1e-6)
    assert ls["scan_time"] == pytest.approx(0.02, rel=1e-6)
    assert ls["range_min"] == pytest.approx(0.05) and ls["range_max"] == pytest.approx(20.0)
    nan = np.isnan(scan.ranges)
    assert ls["ranges"].shape == (271,)
    assert np.all(np.isposinf(ls["ranges"][nan]))  # REP 117: no return = +Inf
    np.testing.assert_array_equal(ls["ranges"][~nan], scan.ranges[~nan])
    np.testing.assert_array_equal(ls["intensities"], scan.intensities)

    markers = decode_marker_array(got[lines_key].payload.to_bytes())
    assert [m["action"] for m in markers] == [3, 0]  # DELETEALL, ADD
    delete_all, line_list = markers
    assert delete_all["ns"] == line_list["ns"] == "lines"
    assert line_list["type"] == 5  # LINE_LIST
    assert line_list["header"] == ls["header"]
    assert line_list["orientation"] == (0.0, 0.0, 0.0, 1.0)
    assert line_list["scale"][0] == pytest.approx(0.03)
    assert line_list["color"][3] == pytest.approx(1.0)
    assert line_list["points"] == [
        (1.25, -0.5, 0.0),
        (3.5, 2.75, 0.0),
        (-2.0, 4.0, 0.0),
        (-2.0, -4.0, 0.0),
    ]


def test_liveliness_tokens_follow_rmw_zenoh_format(sessions: tuple[zenoh.Session, ...]) -> None:
    pub, sub = sessions
    zid = str(pub.zid())
    config = Ros2Config(node="lidar", namespace="/robot1", domain=7, lines_topic="segments")
    with Ros2Output(pub, config) as output:
        tokens = _tokens(sub, "@ros2_lv/7/**", 3)
        head = f"@ros2_lv/7/{zid}/0"
        tail = "%/%robot1/lidar"
        assert tokens == sorted(
            [
                f"{head}/0/NN/{tail}",
                f"{head}/1/MP/{tail}/%scan/{LASERSCAN_DDS}/{LASERSCAN_HASH}/2::,5:,:,:,,",
                f"{head}/2/MP/{tail}/%robot1%segments/{MARKERARRAY_DDS}/{MARKERARRAY_HASH}"
                "/::,10:,:,:,,",
            ]
        )
        assert output.names.scan.key == f"7/scan/{LASERSCAN_DDS}/{LASERSCAN_HASH}"
        assert output.names.lines.key == f"7/robot1/segments/{MARKERARRAY_DDS}/{MARKERARRAY_HASH}"
        # the gid is fixed by the liveliness key, so a restarted node gets the same one
        assert (
            output.names.scan.gid
            == hashlib.blake2b(output.names.scan.token.encode(), digest_size=16).digest()
        )
        # the data really flows on the namespaced key
        got = _collect(sub, output, make_scan(intensities=False), [], [output.names.lines.key])
        markers = decode_marker_array(got[output.names.lines.key].payload.to_bytes())
        assert [m["action"] for m in markers] == [3]  # no lines: only DELETEALL
    # close() withdraws the node from the ROS graph
    deadline = time.monotonic() + 10
    while _tokens(sub, "@ros2_lv/7/**", 0) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert _tokens(sub, "@ros2_lv/7/**", 0) == []


# --- pure parts ------------------------------------------------------------------------------


def test_scan_without_intensities_and_humble_keys() -> None:
    enc = Ros2Encoder(Ros2Config(distro="humble"))
    assert enc.type_hashes == {
        "sensor_msgs/msg/LaserScan": "TypeHashNotSupported",
        "visualization_msgs/msg/MarkerArray": "TypeHashNotSupported",
    }
    msg = decode_laserscan(enc.encode_scan(make_scan(n=541, intensities=False)))
    assert msg["ranges"].shape == (541,) and msg["intensities"].shape == (0,)
    assert msg["header"]["frame_id"] == "laser"


def test_stamps_split_exactly() -> None:
    assert split_stamp(1.5) == (1, 500_000_000)
    assert split_stamp(0.0) == (0, 0)
    for t in (1_700_000_000.9999999999, 1_700_000_000.12345, 12.000000000999):
        sec, nsec = split_stamp(t)
        assert 0 <= nsec < 1_000_000_000
        assert abs(sec + nsec * 1e-9 - t) < 1e-6
    with pytest.raises(ValueError):
        split_stamp(math.nan)


def test_topic_resolution() -> None:
    assert resolve_topic("/scan", "/r") == "/scan"
    assert resolve_topic("scan", "/r") == "/r/scan"
    assert resolve_topic("scan", "/") == "/scan"
    assert resolve_topic("a/b", "/") == "/a/b"


@pytest.mark.parametrize(
    "table",
    [
        {"node": "9lives"},
        {"node": "my-node"},
        {"namespace": "robot"},
        {"domain": -1},
        {"domain": 300},
        {"domain": "0"},
        {"frame_id": ""},
        {"scan_topic": "/scan/"},
        {"scan_topic": "/lines"},
        {"lines_topic": "bad topic"},
        {"distro": "foxy"},
        {"line_width": 0},
        {"colour": "red"},
    ],
)
def test_bad_config_is_a_config_error(table: dict[str, Any]) -> None:
    with pytest.raises(ConfigError) as info:
        Ros2Config.from_mapping(table)
    assert isinstance(info.value, ScansegError)


def test_config_from_mapping() -> None:
    c = Ros2Config.from_mapping({"frame_id": "base_laser", "scan_topic": "front/scan", "domain": 3})
    assert c.frame_id == "base_laser" and c.domain == 3
    assert c.resolved_scan_topic == "/front/scan" and c.resolved_lines_topic == "/lines"


def test_two_nodes_on_one_session_get_distinct_entity_ids(
    sessions: tuple[zenoh.Session, ...],
) -> None:
    pub, sub = sessions
    zid = str(pub.zid())
    front = Ros2Output(pub, Ros2Config(node="front", namespace="/front", domain=3))
    rear = Ros2Output(pub, Ros2Config(node="rear", namespace="/rear", domain=3))
    try:
        tokens = _tokens(sub, f"@ros2_lv/3/{zid}/**", 6)
        ids = sorted(tuple(t.split("/")[3:6]) for t in tokens)  # nid, eid, kind
        assert ids == [
            ("0", "0", "NN"),
            ("0", "1", "MP"),
            ("0", "2", "MP"),
            ("3", "3", "NN"),
            ("3", "4", "MP"),
            ("3", "5", "MP"),
        ]
        gids = {n.gid for o in (front, rear) for n in (o.names.scan, o.names.lines)}
        assert len(gids) == 4
    finally:
        front.close()
        rear.close()
