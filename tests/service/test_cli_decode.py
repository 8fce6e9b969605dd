"""``scanseg decode``: text and jsonl output on real captures, error rows, unreadable files."""

from __future__ import annotations

import json
from pathlib import Path

from driver.cola import Dialect, answer, encode_telegram, frame_b, request_read
from service.cli.main import main

DATA = Path(__file__).resolve().parents[1] / "data"
LMS511 = DATA / "sick_scan_xd__20210302_lms511.pcapng.json"
RMS = DATA / "sick_scan_xd__20221018_rms_1xxx_ascii_rms2_objects.pcapng.json"
EXAMPLE = DATA / "sick_scan_xd__example.pcapng"

SCAN_FIELDS = {
    "version",
    "device_number",
    "serial_number",
    "device_status",
    "telegram_counter",
    "scan_counter",
    "time_since_startup_us",
    "time_of_transmission_us",
    "scan_frequency_hz",
    "measurement_frequency",
    "channels",
}
CHANNEL_FIELDS = {"name", "scale", "offset", "start_angle_deg", "step_deg", "values"}


def run_jsonl(capsys, path) -> list[dict]:
    assert main(["decode", str(path), "--format", "jsonl"]) == 0
    out = capsys.readouterr().out
    return [json.loads(line) for line in out.splitlines()]


def test_jsonl_on_a_real_capture(capsys):
    rows = run_jsonl(capsys, LMS511)
    assert len(rows) == 276
    assert rows[0]["command"] == "sMN SetAccessMode" and rows[0]["dialect"] == "B"
    assert rows[0]["args"] == {"level": 3, "password_hash": 0xF4724744}
    scans = [r for r in rows if r["command"] == "sSN LMDscandata"]
    assert len(scans) == 174
    s = scans[0]
    assert s.keys() >= SCAN_FIELDS
    assert s["serial_number"] == 18110550 and s["scan_frequency_hz"] == 25.0
    assert s["device_status"] == [1, 0] and s["measurement_frequency"] == 540
    dist, rssi = s["channels"]
    assert dist.keys() >= CHANNEL_FIELDS
    assert (dist["name"], dist["start_angle_deg"], dist["step_deg"]) == ("DIST1", -5.0, 0.1667)
    assert len(dist["values"]) == 1141 and all(isinstance(v, int) for v in dist["values"])
    assert rssi["name"] == "RSSI1" and max(rssi["values"]) <= 255
    fw = next(r for r in rows if r["command"] == "sRA FirmwareVersion")
    assert fw["args"] == {"version": "V1.80    "}
    lfe = next(r for r in rows if r["command"] == "sSN LFErec")
    assert "raw" in lfe and bytes.fromhex(lfe["raw"])[:2] == b"\x00\x04"


def test_jsonl_cola_a_and_text(capsys):
    rows = run_jsonl(capsys, RMS)
    assert {r["dialect"] for r in rows} == {"A"}
    loc = next(r for r in rows if r["command"] == "sRA LocationName")
    assert loc["args"] == {"location": "SN 20439907"}
    radar = next(r for r in rows if r["command"] == "sSN LMDradardata")
    assert radar["text"].startswith("2 1 15494D8")
    assert main(["decode", str(RMS)]) == 0
    out = capsys.readouterr()
    lines = out.out.splitlines()
    assert len(lines) == 35
    assert lines[0].endswith("client A sRN SCdevicestate")
    assert "sRA LocationName location=SN 20439907" in out.out
    assert "35 telegrams" in out.err


def test_pcapng_scans(capsys):
    rows = run_jsonl(capsys, EXAMPLE)
    assert len(rows) == 766 and all(r["command"] == "sSN LMDscandata" for r in rows)
    assert all(r["direction"] == "device" for r in rows)


def test_error_rows_and_decoding_goes_on(tmp_path, capsys):
    good = encode_telegram(request_read("STlms"), Dialect.B)
    bad = bytearray(encode_telegram(answer("sRA", "SCdevicestate", 1), Dialect.B))
    bad[-1] ^= 0xFF
    wrong_args = frame_b(b"sRA SCdevicestate \x01\x02")
    sfa = encode_telegram(answer("sAN", "Run", 1), Dialect.A) + frame_b(b"sFA\x00\x03")
    path = tmp_path / "stream.bin"
    path.write_bytes(b"xyz" + good + bytes(bad) + wrong_args + sfa)
    rows = run_jsonl(capsys, path)
    kinds = [("error" if "error" in r else r["command"]) for r in rows]
    assert kinds == ["error", "sRN STlms", "error", "error", "sAN Run", "sFA"]
    assert rows[0]["offset"] == 0 and rows[2]["offset"] == 3 + len(good)
    assert "checksum" in rows[2]["error"] and "left over" in rows[3]["error"]
    assert rows[4]["dialect"] == "A" and rows[4]["args"] == {"success": 1}
    assert rows[5]["error_code"] == 3 and rows[5]["error_name"] == "VARIABLE_UNKNOWNINDEX"
    assert main(["decode", str(path)]) == 0
    text = capsys.readouterr().out
    assert "! offset 0 (+3)" in text and "sFA 3 (VARIABLE_UNKNOWNINDEX)" in text


def test_unreadable_file_exits_1_with_one_line(tmp_path, capsys):
    assert main(["decode", str(tmp_path / "nope.pcap")]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "nope.pcap" in err and err.startswith("error: ")
    bad = tmp_path / "bad.json"
    bad.write_text("[{")
    assert main(["decode", str(bad), "--format", "jsonl"]) == 1
    assert capsys.readouterr().err.startswith("error: ")
