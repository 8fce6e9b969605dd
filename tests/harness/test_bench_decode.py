"""``scanseg bench decode``: it measures real decodes and prints one JSON object per dialect.

No assertion on speed here (speed lives in the benchmark's output), only on what is measured.
"""

from __future__ import annotations

import json
from pathlib import Path

from driver.cola import ColaConnection, Dialect, Role, answer, encode_telegram, scan_equal
from harness.bench.decode import bench, synthetic_scan
from service.cli.main import main

DATA = Path(__file__).resolve().parents[1] / "data"


def test_synthetic_scan_is_a_541_beam_lms100_scan():
    s = synthetic_scan()
    d = s.channel("DIST1")
    assert d.values.shape == (541,) and (d.start_angle, d.step) == (-450000, 5000)
    assert 0 < int(d.values.max()) <= 20000 and s.scan_frequency == 5000
    b = encode_telegram(answer("sSN", "LMDscandata", s), Dialect.B)
    assert len(b) == 1191  # the LMS111 scan size of cola-lms1xx.md 1.3
    conn = ColaConnection(Role.CLIENT)
    conn.receive_data(b)
    assert scan_equal(conn.next_event().args[0], s)


def test_bench_cli_json_without_file(capsys):
    assert main(["bench", "decode", "--json", "--samples", "50"]) == 0
    rows = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert [r["dialect"] for r in rows] == ["B", "A"]
    for r in rows:
        assert r["beams"] == 541 and r["telegrams"] == 1 and r["samples"] >= 50
        assert r["us_per_telegram"] > 0 and r["source"] == "synthetic"
    assert rows[1]["bytes_per_telegram"] > rows[0]["bytes_per_telegram"]


def test_bench_on_a_capture_re_encodes_the_missing_dialect():
    rows = bench(str(DATA / "sick_scan_xd__20210302_lms511.pcapng.json"), samples=10)
    b, a = rows
    assert (b["source"], a["source"]) == ("file", "re-encoded")
    assert b["telegrams"] == a["telegrams"] == 174 and b["beams"] == 1141
    assert b["channels"] == 2


def test_bench_text_output(capsys):
    assert main(["bench", "decode", "--samples", "20"]) == 0
    out = capsys.readouterr().out
    assert "CoLa-B:" in out and "CoLa-A:" in out and "us/telegram" in out


def test_bench_without_scans_fails_cleanly(capsys):
    rms = DATA / "sick_scan_xd__20221018_rms_1xxx_ascii_rms2_objects.pcapng.json"
    assert main(["bench", "decode", str(rms)]) == 1
    assert "no LMDscandata" in capsys.readouterr().err
