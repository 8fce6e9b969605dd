"""driver.captures.cola: raw streams, pcapng.json, pcap/pcapng (TCP reassembly) and recordings."""

from __future__ import annotations

import json
import struct
from pathlib import Path

import pytest

from driver.captures import (
    CapturedTelegram,
    CaptureStats,
    Deduplicator,
    detect_format,
    read_capture,
    read_scans,
)
from driver.cola import (
    Dialect,
    ProtocolIssue,
    ScanData,
    Telegram,
    answer,
    encode_telegram,
    request_read,
)
from driver.errors import CaptureError
from driver.recording import RecordingWriter

DATA = Path(__file__).resolve().parents[2] / "data"
EXAMPLE = DATA / "sick_scan_xd__example.pcapng"
LMS511 = DATA / "sick_scan_xd__20210302_lms511.pcapng.json"
MRS = DATA / "sick_scan_xd__mrs1xxx_test01_tcp_data.json"
RMS = DATA / "sick_scan_xd__20221018_rms_1xxx_ascii_rms2_objects.pcapng.json"
TIM = DATA / "sick_scan_xd__20210125-tim781s-scandata.pcapng.json"


def json_frames(path: Path) -> list[bytes]:
    return [
        bytes.fromhex(e["_source"]["layers"]["tcp"]["tcp.payload"].replace(":", ""))
        for e in json.loads(path.read_text())
    ]


def telegrams(items):
    return [i for i in items if not i.is_issue]


# --- pcapng.json --------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("path", "count", "dups"),
    [(LMS511, 276, 1), (TIM, 277, 0), (MRS, 209, 1), (RMS, 35, 0)],
    ids=["lms511", "tim781s", "mrs1104", "rms2731"],
)
def test_json_captures(path, count, dups):
    st = CaptureStats()
    items = list(read_capture(path, stats=st))
    assert st.format == "json" and st.issues == 0 and st.duplicates == dups
    assert len(items) == count == st.telegrams
    frames = json_frames(path)
    raws = [i.raw for i in items]
    assert all(r in frames for r in raws)
    for i in items:
        t = i.telegram
        assert isinstance(t, Telegram) and isinstance(i.time, float)
        assert i.direction == ("client" if t.kind in ("sRN", "sWN", "sMN", "sEN") else "device")
        assert encode_telegram(t, i.dialect) == i.raw
    assert len(list(read_capture(path, dedupe=False))) == len(frames)


def test_lms511_duplicate_is_the_retransmitted_lidoutputstate():
    all_items = list(read_capture(LMS511, dedupe=False))
    kept = list(read_capture(LMS511))
    cmds = [i.telegram.command for i in all_items]
    assert cmds.count("sSN LIDoutputstate") == 4
    assert [i.telegram.command for i in kept].count("sSN LIDoutputstate") == 3
    # the SCdevicestate polls of the MRS are all kept (each answers a new request)
    mrs = [i.telegram.command for i in read_capture(MRS)]
    assert mrs.count("sRN SCdevicestate") == mrs.count("sRA SCdevicestate") == 18


def item(tel: Telegram, t: float, dialect=Dialect.B) -> CapturedTelegram:
    raw = encode_telegram(tel, dialect)
    d = "client" if tel.kind in ("sRN", "sWN", "sMN", "sEN") else "device"
    return CapturedTelegram(t, d, tel, raw, dialect)


def test_deduplicator_rules():
    dd = Deduplicator()
    req = request_read("LIDinputstate")
    ans = answer("sRA", "LIDinputstate", 1, 0, 2, 2, 2, 2, None)
    other = request_read("LMDscandatacfg")
    seq = [
        (item(req, 0.0), False),
        (item(ans, 0.001), False),
        (item(other, 0.002), False),
        (item(ans, 0.003), True),  # the copy arrives after the next request: a retransmission
        (item(req, 0.5), False),  # a new poll ...
        (item(req, 0.52), True),  # (its retransmitted copy, not answered in between)
        (item(ans, 0.53), False),  # ... and its answer are kept
        (item(req, 0.6), False),  # the next poll after the answer
        (item(ans, 5.0), False),  # far outside the window
    ]
    for it, dup in seq:
        assert dd.is_duplicate(it) is dup, it.telegram.command
    # an answered request repeated at the same time stamp is a new request (RMS2731 pairs)
    dd = Deduplicator()
    w1 = Telegram("sWN", "TransmitTargets", (), None)
    wa = answer("sWA", "TransmitTargets")
    flags = [dd.is_duplicate(item(x, 1.43, Dialect.A)) for x in (w1, wa, w1, wa, wa)]
    assert flags == [False, False, False, False, True]


def test_deduplicator_keeps_legit_repeats_with_new_requests():
    dd = Deduplicator()
    w1 = request_read("TransmitTargets")
    w2 = request_read("TransmitObjects")
    wa = answer("sWA", "TransmitTargets")
    assert not dd.is_duplicate(item(w1, 1.0))
    assert not dd.is_duplicate(item(wa, 1.0))
    assert not dd.is_duplicate(item(w2, 1.0))
    assert not dd.is_duplicate(item(w1, 1.0))
    assert not dd.is_duplicate(item(wa, 1.0))


# --- the real pcapng -------------------------------------------------------------------------


def test_example_pcapng_has_766_scans_from_port_2112():
    st = CaptureStats()
    items = list(read_capture(EXAMPLE, stats=st))
    assert st.format == "pcapng" and st.issues == 0 and st.packets > 766
    assert len(items) == 766
    assert all(i.direction == "device" for i in items)
    assert all(i.telegram.command == "sSN LMDscandata" for i in items)
    times = [i.time for i in items]
    assert times == sorted(times) and times[0] > 1e9  # epoch seconds
    scans = [s for _, s in read_scans(EXAMPLE)]
    assert len(scans) == 766 and all(isinstance(s, ScanData) for s in scans)
    counters = [s.telegram_counter for s in scans]
    assert len(set(counters)) == 766
    for i in items:  # every scan re-encodes to its captured bytes
        assert encode_telegram(i.telegram, Dialect.B) == i.raw


# --- synthetic pcap / pcapng ---------------------------------------------------------------------

DEV = (bytes([192, 168, 0, 1]), 2112)
HOST = (bytes([192, 168, 0, 100]), 40000)


def tcp_packet(src, dst, seq, payload, flags=0x18, v6=False):
    tcp = struct.pack(">HHIIBBHHH", src[1], dst[1], seq, 0, 5 << 4, flags, 65535, 0, 0) + payload
    if v6:
        s6 = b"\x20\x01" + bytes(12) + src[0][2:]
        d6 = b"\x20\x01" + bytes(12) + dst[0][2:]
        return struct.pack(">IHBB", 6 << 28, len(tcp), 6, 64) + s6 + d6 + tcp
    ip = struct.pack(">BBHHHBBH4s4s", 0x45, 0, 20 + len(tcp), 1, 0x4000, 64, 6, 0, src[0], dst[0])
    return ip + tcp


def ether(ip, vlan=False, v6=False):
    etype = b"\x86\xdd" if v6 else b"\x08\x00"
    tag = b"\x81\x00\x00\x05" if vlan else b""
    return b"\x00\x11\x22\x33\x44\x55" + b"\x66\x77\x88\x99\xaa\xbb" + tag + etype + ip


def sll(ip):
    return struct.pack(">HHH8sH", 0, 1, 6, b"\x00" * 8, 0x0800) + ip


def write_pcap(path, packets, linktype=1, order="<", nano=False):
    magic = 0xA1B23C4D if nano else 0xA1B2C3D4
    out = [struct.pack(order + "IHHiIII", magic, 2, 4, 0, 0, 65535, linktype)]
    for t, data in packets:
        sec = int(t)
        frac = round((t - sec) * (1e9 if nano else 1e6))
        out.append(struct.pack(order + "IIII", sec, frac, len(data), len(data)) + data)
    path.write_bytes(b"".join(out))


def write_pcapng(path, packets, linktype=1, order="<", simple=False):
    def block(btype, body):
        body += b"\x00" * (-len(body) % 4)
        n = len(body) + 12
        return struct.pack(order + "II", btype, n) + body + struct.pack(order + "I", n)

    shb = block(0x0A0D0D0A, struct.pack(order + "IHHq", 0x1A2B3C4D, 1, 0, -1))
    # IDB with if_tsresol = 9 (ns)
    opts = struct.pack(order + "HH", 9, 1) + b"\x09\x00\x00\x00" + struct.pack(order + "HH", 0, 0)
    idb = block(1, struct.pack(order + "HHI", linktype, 0, 65535) + opts)
    out = [shb, idb, block(5, b"\x00" * 8)]  # plus an unknown block type to skip
    for t, data in packets:
        if simple:
            out.append(block(3, struct.pack(order + "I", len(data)) + data))
        else:
            ts = round(t * 1e9)
            head = struct.pack(order + "IIIII", 0, ts >> 32, ts & 0xFFFFFFFF, len(data), len(data))
            out.append(block(6, head + data))
    path.write_bytes(b"".join(out))


SESSION = json_frames(LMS511)[:40]  # requests and answers, in order


def session_segments(split=700, v6=False):
    """(time, src, dst, seq, payload) for the LMS511 start-up, frames cut into segments."""
    segs = []
    seq = {"c": 1000, "d": 5000}
    t = 100.0
    for f in SESSION:
        side = "c" if f[8:11] in (b"sRN", b"sWN", b"sMN", b"sEN") else "d"
        src, dst = (HOST, DEV) if side == "c" else (DEV, HOST)
        for k in range(0, len(f), split):
            part = f[k : k + split]
            segs.append((t, src, dst, seq[side], part))
            seq[side] += len(part)
            t += 0.001
    return segs


def expected_commands():
    return [encode_cmd(f) for f in SESSION]


def encode_cmd(frame: bytes) -> str:
    payload = frame[8:-1]
    j = payload.find(b" ", 4)
    return payload[: j if j > 0 else len(payload)].decode()


def read_cmds(path, **kw):
    items = list(read_capture(path, **kw))
    return [i.telegram.command for i in items if not i.is_issue], items


@pytest.mark.parametrize(
    ("writer", "kw"),
    [
        (write_pcap, {}),
        (write_pcap, {"order": ">"}),
        (write_pcap, {"nano": True}),
        (write_pcapng, {}),
        (write_pcapng, {"order": ">"}),
        (write_pcapng, {"simple": True}),
    ],
    ids=["pcap-le", "pcap-be", "pcap-ns", "pcapng-le", "pcapng-be", "pcapng-spb"],
)
def test_pcap_containers(tmp_path, writer, kw):
    segs = session_segments(split=7)
    packets = [(t, ether(tcp_packet(s, d, q, p))) for t, s, d, q, p in segs]
    path = tmp_path / "cap.bin"
    writer(path, packets, **kw)
    cmds, items = read_cmds(path)
    assert cmds == expected_commands()
    assert not any(i.is_issue for i in items)
    dirs = {i.telegram.command.split()[0]: i.direction for i in items}
    assert dirs["sRN"] == "client" and dirs["sRA"] == "device"
    if not kw.get("simple"):
        assert abs(items[0].time - 100.0) < 0.1


@pytest.mark.parametrize("link", ["vlan", "sll", "raw", "ipv6"])
def test_link_layers(tmp_path, link):
    segs = session_segments(split=300)
    v6 = link == "ipv6"
    pkts = []
    for t, s, d, q, p in segs:
        ip = tcp_packet(s, d, q, p, v6=v6)
        frame = {
            "vlan": ether(ip, vlan=True),
            "sll": sll(ip),
            "raw": ip,
            "ipv6": ether(ip, v6=True),
        }
        pkts.append((t, frame[link]))
    linktype = {"vlan": 1, "sll": 113, "raw": 101, "ipv6": 1}[link]
    path = tmp_path / "cap.pcap"
    write_pcap(path, pkts, linktype=linktype)
    cmds, _ = read_cmds(path)
    assert cmds == expected_commands()


def test_tcp_reordering_retransmission_and_overlap(tmp_path):
    segs = session_segments(split=5)
    pkts = []
    for k, (t, s, d, q, p) in enumerate(segs):
        pkts.append((t, s, d, q, p))
        if k % 7 == 3:
            pkts.append((t, s, d, q, p))  # retransmitted copy
        if k % 11 == 5 and len(p) > 2:
            pkts.append((t, s, d, q + 1, p[1:]))  # overlapping retransmission
    # swap neighbours to put segments out of order
    for k in range(2, len(pkts) - 1, 9):
        pkts[k], pkts[k + 1] = pkts[k + 1], pkts[k]
    # a SYN at the start of the client side (sequence starts at ISN + 1)
    syn = (99.0, HOST, DEV, 999, b"")
    packets = [(syn[0], ether(tcp_packet(syn[1], syn[2], syn[3], b"", flags=0x02)))] * 2
    packets += [(t, ether(tcp_packet(s, d, q, p))) for t, s, d, q, p in pkts]
    path = tmp_path / "messy.pcapng"
    write_pcapng(path, packets)
    st = CaptureStats()
    cmds, items = read_cmds(path, stats=st)
    assert cmds == expected_commands()
    assert st.retransmitted_segments > 0 and not any(i.is_issue for i in items)


def test_tcp_gap_is_reported_and_reading_goes_on(tmp_path):
    segs = session_segments(split=40)
    # drop one device segment in the middle of a long answer
    device = [k for k, (_, s, _, _, _) in enumerate(segs) if s == DEV]
    victim = device[len(device) // 2]
    lost = segs.pop(victim)
    packets = [(t, ether(tcp_packet(s, d, q, p))) for t, s, d, q, p in segs]
    path = tmp_path / "gap.pcap"
    write_pcap(path, packets)
    st = CaptureStats()
    cmds, items = read_cmds(path, stats=st)
    assert st.gaps == 1 and any(i.is_issue for i in items)
    assert "missing" in str(next(i for i in items if i.is_issue).telegram.error)
    assert len(cmds) >= len(expected_commands()) - 2  # at most the hit telegram(s) lost
    assert cmds[-1] == expected_commands()[-1]
    assert lost


def test_non_cola_ports_are_sniffed_when_no_cola_port(tmp_path):
    dev = (DEV[0], 9999)
    frames = [encode_telegram(request_read("STlms"), Dialect.A)]
    packets = [(1.0, ether(tcp_packet(HOST, dev, 1, frames[0])))]
    # plus unrelated TCP traffic that is not CoLa
    packets.append((1.1, ether(tcp_packet(HOST, (DEV[0], 80), 1, b"GET / HTTP/1.1\r\n"))))
    path = tmp_path / "other.pcap"
    write_pcap(path, packets)
    cmds, _ = read_cmds(path)
    assert cmds == ["sRN STlms"]


def test_corrupt_pcap_tail_is_reported(tmp_path):
    segs = session_segments(split=1000)
    packets = [(t, ether(tcp_packet(s, d, q, p))) for t, s, d, q, p in segs]
    path = tmp_path / "cut.pcap"
    write_pcap(path, packets)
    data = path.read_bytes()
    path.write_bytes(data[:-30])
    cmds, items = read_cmds(path)
    assert cmds == expected_commands()[: len(cmds)] and len(cmds) >= len(SESSION) - 2
    assert any(i.is_issue for i in items)


# --- raw streams and recordings ----------------------------------------------------------------


def test_raw_stream_file(tmp_path):
    frames = json_frames(RMS)
    path = tmp_path / "nc.bin"
    path.write_bytes(b"junk" + b"".join(frames))
    items = list(read_capture(path))
    assert isinstance(items[0].telegram, ProtocolIssue) and items[0].raw == b"junk"
    assert [i.raw for i in items[1:]] == frames
    assert all(i.time is None for i in items)
    assert items[1].direction == "client" and items[2].direction == "device"
    assert detect_format(path.read_bytes()[:64]) == "raw"


def test_recording_file(tmp_path):
    frames = SESSION
    path = tmp_path / "s.rec"
    with RecordingWriter(path, {"sensor": "tcp://x"}) as w:
        for k, f in enumerate(frames):
            side = "client" if f[8:11] in (b"sRN", b"sWN", b"sMN", b"sEN") else "device"
            # split each frame into two records to check re-framing
            w.write(side, f[:9], time_ns=10**9 * (k + 1))
            w.write(side, f[9:], time_ns=10**9 * (k + 1) + 500)
    items = list(read_capture(path))
    assert [i.telegram.command for i in items] == expected_commands()
    assert [i.raw for i in items] == frames
    assert items[0].time == pytest.approx(1.0000005)
    # a recording cut inside a record: the issue is reported, the rest still comes
    data = path.read_bytes()
    path.write_bytes(data[:-5])
    items = list(read_capture(path))
    assert any(i.is_issue for i in items)
    assert [i.telegram.command for i in items if not i.is_issue] == expected_commands()[:-1]


def test_unreadable_files(tmp_path):
    with pytest.raises(CaptureError):
        list(read_capture(tmp_path / "missing.pcap"))
    with pytest.raises(CaptureError):
        list(read_capture(tmp_path))
    bad = tmp_path / "bad.json"
    bad.write_text("[{not json")
    with pytest.raises(CaptureError):
        list(read_capture(bad))
    weird = tmp_path / "weird.json"
    weird.write_text('[{"_source": {}}, 5]')
    items = list(read_capture(weird))
    assert len(items) == 2 and all(i.is_issue for i in items)
