"""driver.recording: the scanseg recording format, written and read back."""

from __future__ import annotations

import io

import pytest

from driver.errors import CaptureError
from driver.recording import MAGIC, RecordingWriter, read_header, read_recording


def test_write_read_round_trip(tmp_path):
    path = tmp_path / "session.rec"
    with RecordingWriter(path, {"sensor": "tcp://127.0.0.1:2112", "dialect": "B"}) as w:
        w.write("client", b"\x02sRN STlms\x03", time_ns=1_000)
        w.write("device", b"\x02sRA STlms 7 0 8 00:00:00 8 01.01.06 0 0 0\x03", time_ns=2_500)
        w.write("device", b"", time_ns=3_000)
        assert w.records == 3
    meta = read_header(path)
    assert meta["sensor"] == "tcp://127.0.0.1:2112" and meta["format"] == "scanseg-recording"
    chunks = list(read_recording(path))
    assert [(c.time_ns, c.direction, c.data[:8]) for c in chunks] == [
        (1000, "client", b"\x02sRN STl"),
        (2500, "device", b"\x02sRA STl"),
        (3000, "device", b""),
    ]
    assert all(c.complete for c in chunks) and chunks[1].time_s == 2.5e-6
    assert path.read_bytes().startswith(MAGIC)


def test_writer_on_a_file_object_and_bad_direction():
    buf = io.BytesIO()
    w = RecordingWriter(buf)
    w.write("device", b"abc", time_ns=5)
    with pytest.raises(ValueError):
        w.write("sensor", b"x")
    w.close()
    assert buf.getvalue().endswith(b"\x00\x00\x00\x00\x00\x00\x00\x05D\x00\x00\x00\x03abc")


def test_truncated_recording_yields_the_partial_record(tmp_path):
    path = tmp_path / "cut.rec"
    with RecordingWriter(path) as w:
        w.write("device", b"0123456789", time_ns=7)
        w.write("device", b"abcdefghij", time_ns=8)
    data = path.read_bytes()
    path.write_bytes(data[:-4])
    chunks = list(read_recording(path))
    assert chunks[0].complete and chunks[0].data == b"0123456789"
    assert not chunks[1].complete and chunks[1].data == b"abcdef"


def test_not_a_recording(tmp_path):
    path = tmp_path / "x.rec"
    path.write_bytes(b"hello\n")
    with pytest.raises(CaptureError):
        read_header(path)
    path.write_bytes(MAGIC + b"not json\n")
    with pytest.raises(CaptureError):
        list(read_recording(path))
    with pytest.raises(CaptureError):
        read_header(tmp_path / "missing.rec")
    path.write_bytes(MAGIC + b"{}\n" + b"\x00" * 8 + b"X" + b"\x00\x00\x00\x01" + b"z")
    with pytest.raises(CaptureError, match="corrupt record"):
        list(read_recording(path))
