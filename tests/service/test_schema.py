"""The message schema: round trips, the wire layout other languages read, typed errors."""

from __future__ import annotations

import math

import msgpack
import numpy as np
import pytest

from driver.scan import Scan
from segmenter.line import Line
from service import schema
from service.schema import LineMsg, LinesMsg, ScanMsg, SchemaError, StatusMsg
from tests.service.helpers import make_test_scan


def make_scan(n: int = 271, seq: int = 7, intensities: bool = True) -> Scan:
    return make_test_scan(
        n,
        intensities=intensities,
        angle_increment=math.radians(1.0),
        device_status=(2, 0),
        seq=seq,
    )


def test_scan_round_trip_keeps_every_field_and_nan():
    scan = make_scan()
    msg = ScanMsg.from_scan(scan, "front")
    back = schema.unpack("scanseg/front/scan", msg.to_msgpack())
    assert isinstance(back, ScanMsg)
    assert back.sensor == "front" and back.seq == 7 and back.v == 1
    for name in (
        "stamp",
        "scan_time",
        "time_increment",
        "scan_period",
        "device_time_us",
        "scan_counter",
        "angle_min",
        "angle_increment",
        "range_max",
        "device_status",
    ):
        assert getattr(back, name) == getattr(msg, name), name
    assert back.device_status == (2, 0)
    assert back.ranges.dtype == np.dtype("<f4") and back.ranges.shape == (271,)
    np.testing.assert_array_equal(back.ranges, scan.ranges)  # NaN positions equal too
    assert np.isnan(back.ranges[0])
    np.testing.assert_array_equal(back.intensities, scan.intensities)
    np.testing.assert_allclose(back.angles, scan.angles)


def test_scan_wire_layout_is_plain_msgpack_with_le_float32_bytes():
    msg = ScanMsg.from_scan(make_scan(n=5, intensities=False), "lms100")
    m = msgpack.unpackb(msg.to_msgpack())
    assert m["v"] == 1 and m["sensor"] == "lms100"
    assert isinstance(m["ranges"], bytes) and len(m["ranges"]) == 5 * 4
    assert "intensities" not in m
    assert m["ranges"][4:8] == msg.ranges[1:2].astype("<f4").tobytes()
    assert isinstance(m["stamp"], float) and isinstance(m["device_time_us"], int)
    assert m["device_status"] == [2, 0]
    del m["device_status"]  # a publisher from before the field: the status is taken as ok
    assert ScanMsg.from_msgpack(msgpack.packb(m)).device_status == (0, 0)


def test_lines_round_trip():
    cov = np.array([[1e-4, 2e-6], [2e-6, 3e-5]])
    lines = [
        Line((1.0, -0.5), (1.0, 0.5), 1.0, 0.0, cov, 30, 0.004, 10, 39),
        Line((0.0, 2.0), (-1.5, 2.0), 2.0, math.pi / 2, cov, 20, 0.006, 100, 119),
    ]
    scan = make_scan(seq=11)
    msg = LinesMsg.from_lines(lines, scan, "front")
    back = schema.unpack_lines(msg.to_msgpack())
    assert back == msg
    assert back.scan_seq == 11 and back.stamp == scan.stamp and back.scan_time == scan.scan_time
    assert back.scan_counter == scan.scan_counter
    assert back.lines[0].start == (1.0, -0.5) and back.lines[0].end == (1.0, 0.5)
    assert back.lines[0].covariance == ((1e-4, 2e-6), (2e-6, 3e-5))
    assert back.lines[0].length == pytest.approx(1.0)
    m = msgpack.unpackb(msg.to_msgpack())
    assert set(m) == {
        "v",
        "sensor",
        "seq",
        "stamp",
        "scan_seq",
        "scan_time",
        "scan_counter",
        "lines",
    }
    assert set(m["lines"][0]) >= {"start", "end", "rho", "alpha", "covariance", "n_inliers", "rms"}
    del m["scan_counter"]  # a publisher from before the field
    assert schema.unpack_lines(msgpack.packb(m)).scan_counter is None
    m["scan_counter"] = "7"
    with pytest.raises(schema.SchemaError, match="scan_counter"):
        schema.unpack_lines(msgpack.packb(m))


def test_scan_pack_writes_the_same_bytes_as_the_message():
    for intensities in (True, False):
        scan = make_scan(n=1081, intensities=intensities)
        for seq in (0, 7, 2**40):
            want = ScanMsg.from_scan(scan, "front", seq).to_msgpack()
            assert ScanMsg.pack(scan, "front", seq) == want
        back = schema.unpack_scan(ScanMsg.pack(scan, "front", 3))
        assert back.seq == 3 and back.ranges.tobytes() == scan.ranges.astype("<f4").tobytes()
        assert (back.intensities is not None) == intensities


def test_lines_pack_writes_the_same_bytes_as_the_message():
    from segmenter import make_segmenter
    from service.sources import SyntheticSource

    src = SyntheticSource(step_deg=0.5)
    seg = make_segmenter("hybrid")
    for i in range(5):
        scan = src.make_scan(i)
        lines = seg(scan.ranges, scan.angles)
        assert lines
        want = LinesMsg.from_lines(lines, scan, "front", seq=i, scan_seq=i).to_msgpack()
        assert LinesMsg.pack(lines, scan, "front", i, i) == want
    assert (
        LinesMsg.pack([], scan, "front", 7, 7)
        == LinesMsg.from_lines([], scan, "front", seq=7, scan_seq=7).to_msgpack()
    )


def test_status_round_trip():
    msg = StatusMsg(
        sensor="front",
        seq=3,
        stamp=1.5,
        state="streaming",
        device={"serial_number": 123, "dialect": "A"},
        config={"step_deg": 1.0},
        scans_in_hz=50.0,
        lines_out_hz=49.9,
        scans_in=150,
        lines_out=149,
        drops={"mailbox": 1, "publish": 0},
        reconnects=0,
        latency_ms={"p50": 0.5, "p99": 1.25, "max": 2.0, "n": 149},
        cpu=0.031,
        rss_bytes=50_000_000,
        segment_ms={"p50": 0.4, "p99": 0.9, "max": 1.5, "n": 149},
        device_health="warning",
        stages_ms={"segment": {"p50": 0.4, "p99": 0.9, "max": 1.5, "n": 149}},
    )
    assert schema.unpack("a/b/status", schema.pack(msg)) == msg
    older = msg.to_dict()
    del older["segment_ms"]  # a daemon from before the field: still a valid status
    del older["device_health"]
    del older["stages_ms"]
    back = StatusMsg.from_msgpack(msgpack.packb(older))
    assert back.segment_ms == {} and back.device_health is None and back.stages_ms == {}
    with pytest.raises(SchemaError, match="stages_ms"):
        StatusMsg.from_msgpack(msgpack.packb({**msg.to_dict(), "stages_ms": {"put": 1.0}}))
    with pytest.raises(SchemaError, match="device_health"):
        StatusMsg.from_msgpack(msgpack.packb({**msg.to_dict(), "device_health": 2}))


def test_ints_written_for_floats_by_other_languages_are_accepted():
    d = ScanMsg.from_scan(make_scan(n=3), "x").to_dict()
    d["stamp"] = 1_700_000_000  # e.g. a JavaScript writer packs whole numbers as ints
    back = ScanMsg.from_msgpack(msgpack.packb(d))
    assert back.stamp == 1_700_000_000.0 and isinstance(back.stamp, float)


@pytest.mark.parametrize(
    "mutate, match",
    [
        (lambda d: d.update(v=2), "version"),
        (lambda d: d.pop("v"), "version"),
        (lambda d: d.pop("seq"), "missing field 'seq'"),
        (lambda d: d.update(seq="7"), "expected int"),
        (lambda d: d.update(seq=True), "bool"),
        (lambda d: d.update(ranges=b"\x00\x00\x00"), "whole number"),
        (lambda d: d.update(ranges=[1.0, 2.0]), "expected bytes"),
        (lambda d: d.update(intensities=b"\x00" * 8), "intensities"),
        (lambda d: d.update(device_status=[2]), "device_status"),
        (lambda d: d.update(device_status=[256, 0]), "device_status"),
        (lambda d: d.update(device_status="ok"), "device_status"),
    ],
)
def test_bad_scan_payloads_raise_schema_error(mutate, match):
    d = ScanMsg.from_scan(make_scan(n=3), "x").to_dict()
    mutate(d)
    with pytest.raises(SchemaError, match=match):
        ScanMsg.from_msgpack(msgpack.packb(d))


def test_garbage_and_wrong_keys_raise_schema_error():
    with pytest.raises(SchemaError):
        schema.unpack_scan(b"\xc1\xc1")
    with pytest.raises(SchemaError):
        schema.unpack_lines(msgpack.packb([1, 2, 3]))
    with pytest.raises(SchemaError, match="not a scanseg message key"):
        schema.unpack("scanseg/front/alive", b"")
    assert isinstance(SchemaError("x"), ValueError)


def test_encodings_and_names():
    assert schema.encoding("scan") == "application/msgpack;scanseg.scan.v1"
    assert schema.encoding("lines") == "application/msgpack;scanseg.lines.v1"
    assert schema.prefix_for("lms100") == "scanseg/lms100"
    with pytest.raises(ValueError):
        schema.validate_name("a/b")
    with pytest.raises(ValueError):
        schema.validate_prefix("scanseg/*")
    assert (
        LineMsg.from_dict(
            LineMsg.from_line(Line((0, 0), (1, 0), 0.0, 1.0, np.eye(2), 2, 0.0, 0, 1)).to_dict()
        ).n_inliers
        == 2
    )


def test_seq_gaps_counts_what_never_arrived_and_survives_a_restart():
    g = schema.SeqGaps()
    assert [g.update(s) for s in (4, 5, 8, 9, 12)] == [0, 0, 2, 0, 2]
    assert g.missed == 4
    assert [g.update(s) for s in (0, 1, 3)] == [0, 0, 1]  # restarted at 0: nothing counted for it
    assert g.missed == 5 and g.last == 3
    assert g.update(3) == 0  # a repeat is no gap
