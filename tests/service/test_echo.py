"""``scanseg echo`` formatting: one compact line per message, JSON without NaN."""

from __future__ import annotations

import io
import json
import math

import numpy as np

from service import schema
from service.cli.echo import Echo, as_json, describe


def _status(**kw) -> schema.StatusMsg:
    base = dict(
        sensor="front", seq=1, stamp=100.0, state="connecting", device=None, config={},
        scans_in_hz=0.0, lines_out_hz=0.0, scans_in=0, lines_out=0,
        drops={"mailbox": 0}, reconnects=0,
        latency_ms={"p50": math.nan, "p99": math.nan, "max": math.nan, "n": 0},
        cpu=0.01, rss_bytes=50 * 2**20,
    )  # fmt: skip
    base.update(kw)
    return schema.StatusMsg(**base)


def test_status_before_any_lines_is_valid_json_and_text():
    st = _status()
    d = as_json("scanseg/front/status", st, 0.001)
    text = json.dumps(d, allow_nan=False)
    assert json.loads(text)["latency_ms"]["p50"] is None
    line = describe("scanseg/front/status", st, 0.001)
    assert line.startswith("status scanseg/front state=connecting") and "p50=-" in line
    assert "\n" not in line


def test_scan_and_lines_lines():
    ranges = np.array([1.0, np.nan, 2.5], dtype=np.float32)
    scan = schema.ScanMsg("front", 4, 10.0, 9.98, 1e-5, 0.02, 1, 2, -2.0, 0.01, 20.0, ranges)
    assert describe("scanseg/front/scan", scan, 0.002) == (
        "scan   scanseg/front seq=4 beams=3 valid=2 min=1.00m max=2.50m age=2.0ms"
    )
    d = as_json("scanseg/front/scan", scan, 0.002)
    assert d["ranges"] == {"n": 3, "valid": 2} and d["seq"] == 4


def test_echo_drains_in_order_and_skips_bad_payloads():
    out = io.StringIO()
    echo = Echo(out, "text")
    st = _status(state="streaming")
    echo.inbox.append(("scanseg/front/status", schema.pack(st), 100.001))
    echo.inbox.append(("scanseg/front/status", b"\xc1", 100.002))
    assert echo.drain() == 2
    rows = out.getvalue().splitlines()
    assert rows[0].startswith("status scanseg/front state=streaming")
    assert rows[1].startswith("error  scanseg/front/status")
    assert echo.rates(1.0).startswith("# rates scanseg/front/status 1.0/s")


def test_echo_counts_messages_that_never_arrived_per_key():
    out = io.StringIO()
    echo = Echo(out, "text", quiet=True)
    for seq in (1, 2, 5, 6, 9):  # 3, 4, 7 and 8 were lost on the way
        echo.inbox.append(("scanseg/front/status", schema.pack(_status(seq=seq)), 100.001))
    for seq in (0, 1):  # another sensor, nothing lost
        echo.inbox.append(("scanseg/back/status", schema.pack(_status(seq=seq)), 100.001))
    assert echo.drain() == 7
    assert echo.missed == {"scanseg/front/status": 4}
    rates = echo.rates(1.0)
    assert "scanseg/front/status 5.0/s age p50=" in rates and rates.count("missed=4") == 1
    assert "missed" not in rates.split(" | ")[0]  # scanseg/back/status comes first, with none
    echo.inbox.append(("scanseg/front/status", schema.pack(_status(seq=1)), 100.001))  # restart
    echo.inbox.append(("scanseg/front/status", schema.pack(_status(seq=2)), 100.001))
    echo.drain()
    assert echo.missed == {"scanseg/front/status": 4}
