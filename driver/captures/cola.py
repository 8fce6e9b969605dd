"""Capture readers: every telegram of a recorded CoLa session, whatever file it is in.

One entry point, :func:`read_capture`, detects the format from the file's content:

* **raw CoLa byte stream** (what ``nc sensor 2111 > file`` records): framed as one stream,
  direction from the telegram kind; no times (``time`` is ``None``);
* **sick_scan_xd pcapng.json**: a JSON list, the frame bytes as colon-hex in
  ``_source.layers.tcp["tcp.payload"]``, seconds since the first packet (a string) in
  ``_source.layers.tcp.Timestamps["tcp.time_relative"]``; direction from the kind;
  retransmitted duplicates dropped (see :class:`Deduplicator`);
* **pcap and pcapng** (our own reader, both byte orders; Ethernet incl. VLAN tags, Linux cooked
  v1/v2, raw IPv4/IPv6, BSD loopback): the TCP payload of the sensor's port (2111/2112, or any
  TCP flow that carries CoLa) in both directions, reassembled in sequence order per connection,
  retransmitted and overlapping segments dropped; times are the capture's (s since the epoch);
* **scanseg recordings** (:mod:`driver.recording`), times in s since the epoch.

Each item is a :class:`CapturedTelegram`; a stretch that cannot be framed or decoded is a
:class:`~driver.cola.ProtocolIssue` in ``telegram`` and reading goes on. An unreadable file raises
:class:`~driver.errors.CaptureError`.

No third-party pcap library is used: the container formats are small and fixed, a reader of ~150
lines has no dependency to install and keeps reading past a corrupt block (dpkt/scapy would be
an extra, heavier dependency for the same four block types).
"""

from __future__ import annotations

import json
import math
import struct
from collections import deque
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from driver.captures.base import LaserScan, ScanReadStats, read_bytes
from driver.cola import (
    EOF,
    NEED_DATA,
    REQUEST_KINDS,
    ColaConnection,
    Dialect,
    ProtocolIssue,
    Role,
    ScanData,
    Telegram,
)
from driver.errors import CaptureError, FramingError
from driver.recording import is_recording, read_recording
from driver.scan import beam_angles

#: TCP ports a CoLa sensor listens on (cola-lms1xx.md 1.3)
COLA_PORTS: frozenset[int] = frozenset({2111, 2112})


@dataclass(frozen=True)
class CapturedTelegram:
    """One telegram (or skipped stretch) of a capture.

    ``time``: seconds (pcap/pcapng and recordings: since the Unix epoch; pcapng.json: since the
    first packet; raw streams: ``None``). ``direction``: ``"device"`` (sent by the sensor) or
    ``"client"``. ``telegram``: the decoded :class:`~driver.cola.Telegram` or a
    :class:`~driver.cola.ProtocolIssue`. ``raw``: the exact frame bytes (or the skipped bytes).
    ``dialect``: the telegram's dialect (``None`` for an issue). ``offset``: byte offset of the
    frame in its direction's stream. ``stream``: which TCP connection / direction stream (0..).
    """

    time: float | None
    direction: str
    telegram: Telegram | ProtocolIssue
    raw: bytes
    dialect: Dialect | None
    offset: int = 0
    stream: int = 0

    @property
    def is_issue(self) -> bool:
        return isinstance(self.telegram, ProtocolIssue)


def _issue(
    t: float | None, direction: str, message: str, offset: int = -1, stream: int = 0
) -> CapturedTelegram:
    """A stretch of the capture that is no telegram: a :class:`FramingError` saying ``message``."""
    issue = ProtocolIssue(offset, 0, FramingError(message), b"")
    return CapturedTelegram(t, direction, issue, b"", None, offset, stream)


@dataclass
class CaptureStats:
    """What a read saw: telegrams, issues, dropped duplicates, TCP repairs."""

    telegrams: int = 0
    issues: int = 0
    duplicates: int = 0
    retransmitted_segments: int = 0
    gaps: int = 0
    packets: int = 0
    format: str = ""


class Deduplicator:
    """Drops retransmitted duplicates of telegrams (pcapng.json captures hold them).

    A telegram is a duplicate when the same bytes came from the same side within ``window_s``
    and nothing made a repetition legitimate in between:

    * events (``sSN``): never repeat byte for byte (counters change), so any copy is dropped;
    * answers: repeat legitimately when a new request with the same name came in between
      (polls of ``SCdevicestate``); ``sFA`` answers any request;
    * requests: repeat legitimately once the device has answered (any answer of that name).
    """

    def __init__(self, window_s: float = 1.0, history: int = 16) -> None:
        self.window_s = window_s
        self._recent: deque[tuple[bytes, float | None, int]] = deque(maxlen=history)
        self._seq = 0
        # last sequence number of a request / answer per name ("" = any, for sFA)
        self._last_request: dict[str, int] = {}
        self._last_answer: dict[str, int] = {}
        self.dropped = 0

    def is_duplicate(self, item: CapturedTelegram) -> bool:
        tel = item.telegram
        if not isinstance(tel, Telegram):
            return False
        self._seq += 1
        seq = self._seq
        dup = False
        for raw, t, s in self._recent:
            if raw != item.raw:
                continue
            if t is not None and item.time is not None and abs(item.time - t) > self.window_s:
                continue
            if tel.kind == "sSN":
                dup = True
            elif tel.kind in REQUEST_KINDS:
                dup = max(self._last_answer.get(tel.name, 0), self._last_answer.get("", 0)) < s
            else:
                dup = self._last_request.get("" if tel.kind == "sFA" else tel.name, 0) < s
            if dup:
                break
        if dup:
            self.dropped += 1
            return True
        self._recent.append((item.raw, item.time, seq))
        if tel.kind in REQUEST_KINDS:
            self._last_request[tel.name] = seq
            self._last_request[""] = seq
        elif tel.kind != "sSN":
            self._last_answer["" if tel.kind == "sFA" else tel.name] = seq
        return False


# --- stream framing helpers ---------------------------------------------------------------------


class _Framer:
    """One direction (or an undirected raw stream) of CoLa bytes -> CapturedTelegram items."""

    def __init__(self, direction: str | None, stream: int = 0) -> None:
        role = {"device": Role.CLIENT, "client": Role.DEVICE}.get(direction or "", Role.MONITOR)
        self.conn = ColaConnection(role, keep_frames=True)
        self.direction = direction
        self.stream = stream

    def feed(self, data: bytes, t: float | None) -> Iterator[CapturedTelegram]:
        conn = self.conn
        for k in range(0, len(data), 1 << 18):
            conn.receive_data(data[k : k + (1 << 18)])
            yield from self._drain(t)

    def close(self, t: float | None) -> Iterator[CapturedTelegram]:
        self.conn.receive_data(b"")
        yield from self._drain(t)

    def _drain(self, t: float | None) -> Iterator[CapturedTelegram]:
        conn = self.conn
        while True:
            ev = conn.next_event()
            if ev is NEED_DATA or ev is EOF:
                return
            assert isinstance(ev, Telegram | ProtocolIssue)
            dialect = ev.dialect if isinstance(ev, Telegram) else None
            request = isinstance(ev, Telegram) and ev.kind in REQUEST_KINDS
            yield CapturedTelegram(
                t,
                self.direction or ("client" if request else "device"),  # undirected: by kind
                ev,
                conn.last_frame,
                dialect,
                conn.last_offset,
                self.stream,
            )


# --- the formats ---------------------------------------------------------------------------------


def _read_raw(path: Path) -> Iterator[CapturedTelegram]:
    framer = _Framer(None)
    with path.open("rb") as f:
        while chunk := f.read(1 << 18):
            yield from framer.feed(chunk, None)
    yield from framer.close(None)


def _read_json(path: Path, dedupe: bool, stats: CaptureStats) -> Iterator[CapturedTelegram]:
    """sick_scan_xd pcap_json_converter output (cola-lms1xx.md 0.3)."""
    try:
        entries = json.loads(path.read_bytes())
    except (ValueError, UnicodeDecodeError) as exc:
        raise CaptureError(f"{path}: not valid JSON: {exc}") from exc
    if isinstance(entries, dict):
        entries = [entries]
    if not isinstance(entries, list):
        raise CaptureError(f"{path}: expected a JSON list of packets")
    framer = _Framer(None)
    dd = Deduplicator() if dedupe else None
    t: float | None = None
    for k, entry in enumerate(entries):
        try:
            tcp = entry["_source"]["layers"]["tcp"]
            hexs = tcp["tcp.payload"]
            payload = bytes.fromhex(hexs.replace(":", ""))
        except (KeyError, TypeError, ValueError, AttributeError) as exc:
            yield _issue(t, "device", f"JSON entry {k}: no readable tcp.payload ({exc!r})")
            continue
        try:
            t = float(tcp["Timestamps"]["tcp.time_relative"])
        except (KeyError, TypeError, ValueError):
            t = None
        for item in framer.feed(payload, t):
            if dd is not None and dd.is_duplicate(item):
                stats.duplicates += 1
                continue
            yield item
    yield from framer.close(t)


# --- pcap / pcapng ------------------------------------------------------------------------------

_PCAP_MAGICS = {
    b"\xd4\xc3\xb2\xa1": ("<", 1e-6),
    b"\xa1\xb2\xc3\xd4": (">", 1e-6),
    b"\x4d\x3c\xb2\xa1": ("<", 1e-9),
    b"\xa1\xb2\x3c\x4d": (">", 1e-9),
}
_PCAPNG_SHB = b"\x0a\x0d\x0d\x0a"
#: a pcapng section's byte-order magic -> struct byte order
_PCAPNG_BYTE_ORDER = {b"\x4d\x3c\x2b\x1a": "<", b"\x1a\x2b\x3c\x4d": ">"}


@dataclass
class _Packet:
    time: float | None
    linktype: int
    data: bytes


def _pcap_packets(data: bytes, path: Path) -> Iterator[_Packet | str]:
    """Classic pcap: global header, then (ts_sec, ts_frac, incl_len, orig_len) + data."""
    order, unit = _PCAP_MAGICS[data[:4]]
    if len(data) < 24:
        raise CaptureError(f"{path}: pcap file shorter than its header")
    linktype = struct.unpack_from(order + "I", data, 20)[0] & 0x0FFFFFFF
    rec = struct.Struct(order + "IIII")
    pos = 24
    n = len(data)
    while pos + 16 <= n:
        sec, frac, incl, _orig = rec.unpack_from(data, pos)
        pos += 16
        if incl > 0x4000000 or pos + incl > n:
            yield f"pcap record at byte {pos - 16} runs past the end of the file"
            return
        yield _Packet(sec + frac * unit, linktype, data[pos : pos + incl])
        pos += incl
    if pos != n:
        yield f"{n - pos} stray bytes at the end of the pcap file"


def _pcapng_packets(data: bytes, path: Path) -> Iterator[_Packet | str]:
    """pcapng: SHB (either byte order), IDB (link type, ts resolution/offset), EPB, SPB, PB."""
    n = len(data)
    pos = 0
    order = "<"
    ifaces: list[tuple[int, float, float]] = []  # (linktype, seconds per tick, offset s)
    while pos + 12 <= n:
        if data[pos : pos + 4] == _PCAPNG_SHB:
            order = _PCAPNG_BYTE_ORDER.get(data[pos + 8 : pos + 12], "")
            if not order:
                yield f"pcapng section header at byte {pos} has a bad byte-order magic"
                return
            ifaces = []
        btype, blen = struct.unpack_from(order + "II", data, pos)
        if blen < 12 or blen % 4 or pos + blen > n:
            yield f"pcapng block at byte {pos} has a bad length {blen}"
            return
        body = data[pos + 8 : pos + blen - 4]
        if btype == 0x00000001 and len(body) >= 8:  # IDB
            linktype = struct.unpack_from(order + "H", body, 0)[0]
            tick, offset = 1e-6, 0.0
            for code, value in _options(body[8:], order):
                if code == 9 and value:
                    r = value[0]
                    tick = 2.0 ** -(r & 0x7F) if r & 0x80 else 10.0 ** -(r & 0x7F)
                elif code == 14 and len(value) >= 8:
                    offset = float(struct.unpack_from(order + "q", value, 0)[0])
            ifaces.append((linktype, tick, offset))
        elif btype in (0x00000006, 0x00000002) and len(body) >= 20:  # EPB / obsolete PB
            if btype == 6:
                iface, hi, lo, caplen, _orig = struct.unpack_from(order + "IIIII", body, 0)
            else:
                iface, _drops, hi, lo, caplen, _orig = struct.unpack_from(order + "HHIIII", body, 0)
            if iface >= len(ifaces):
                yield f"pcapng packet at byte {pos} names unknown interface {iface}"
            else:
                linktype, tick, offset = ifaces[iface]
                ts = ((hi << 32) | lo) * tick + offset
                yield _Packet(ts, linktype, body[20 : 20 + caplen])
        elif btype == 0x00000003 and len(body) >= 4 and ifaces:  # SPB: no time, interface 0
            orig = struct.unpack_from(order + "I", body, 0)[0]
            yield _Packet(None, ifaces[0][0], body[4 : 4 + min(orig, len(body) - 4)])
        pos += blen
    if pos != n:
        yield f"{n - pos} stray bytes at the end of the pcapng file"


def _options(buf: bytes, order: str) -> Iterator[tuple[int, bytes]]:
    pos = 0
    while pos + 4 <= len(buf):
        code, length = struct.unpack_from(order + "HH", buf, pos)
        if code == 0:
            return
        yield code, buf[pos + 4 : pos + 4 + length]
        pos += 4 + ((length + 3) & ~3)


#: Linux cooked link types (v1 113, v2 276): (offset of the protocol type, header size)
_COOKED = {113: (14, 16), 276: (0, 20)}


def _ip_of(linktype: int, frame: bytes) -> bytes | None:
    """The IP packet inside a link-layer frame, or ``None`` when it carries none."""
    if linktype == 1:  # Ethernet
        if len(frame) < 14:
            return None
        etype = int.from_bytes(frame[12:14], "big")
        pos = 14
        while etype in (0x8100, 0x88A8) and len(frame) >= pos + 4:  # VLAN tags
            etype = int.from_bytes(frame[pos + 2 : pos + 4], "big")
            pos += 4
        return frame[pos:] if etype in (0x0800, 0x86DD) else None
    if linktype in _COOKED:  # Linux cooked v1 / v2
        at, size = _COOKED[linktype]
        if len(frame) < size:
            return None
        etype = int.from_bytes(frame[at : at + 2], "big")
        return frame[size:] if etype in (0x0800, 0x86DD) else None
    if linktype in (101, 12, 14, 228, 229):  # raw IP
        return frame
    if linktype in (0, 108):  # BSD loopback / OpenBSD loop: 4-byte family
        return frame[4:] if len(frame) > 4 else None
    return None


@dataclass
class _Segment:
    time: float | None
    src: tuple[bytes, int]
    dst: tuple[bytes, int]
    seq: int
    syn: bool
    rst: bool
    payload: bytes


def _tcp_of(ip: bytes, t: float | None) -> _Segment | str | None:
    if not ip:
        return None
    version = ip[0] >> 4
    if version == 4:
        if len(ip) < 20:
            return "truncated IPv4 header"
        ihl = (ip[0] & 0x0F) * 4
        total = int.from_bytes(ip[2:4], "big")
        if ip[9] != 6:
            return None
        if int.from_bytes(ip[6:8], "big") & 0x3FFF:  # a fragment offset or more fragments
            return "fragmented IPv4 packet (not reassembled)"
        end = min(len(ip), total) if total else len(ip)
        src, dst, tcp = ip[12:16], ip[16:20], ip[ihl:end]
    elif version == 6:
        if len(ip) < 40:
            return "truncated IPv6 header"
        nh = ip[6]
        plen = int.from_bytes(ip[4:6], "big")
        src, dst = ip[8:24], ip[24:40]
        pos = 40
        while nh in (0, 43, 60) and len(ip) >= pos + 8:  # hop-by-hop, routing, dest options
            nh, pos = ip[pos], pos + (ip[pos + 1] + 1) * 8
        if nh != 6:
            return None
        tcp = ip[pos : 40 + plen] if plen else ip[pos:]
    else:
        return None
    if len(tcp) < 20:
        return "truncated TCP header"
    sport, dport, seq = struct.unpack_from(">HHI", tcp, 0)
    doff = (tcp[12] >> 4) * 4
    flags = tcp[13]
    return _Segment(
        t, (src, sport), (dst, dport), seq, bool(flags & 0x02), bool(flags & 0x04), tcp[doff:]
    )


def _seq_after(a: int, b: int) -> int:
    """Signed distance a - b in 32-bit sequence space."""
    d = (a - b) & 0xFFFFFFFF
    return d - (1 << 32) if d & 0x80000000 else d


@dataclass
class _Half:
    """One direction of a TCP connection: reassembly state and its CoLa framer."""

    framer: _Framer
    next_seq: int | None = None
    isn: int | None = None
    pending: dict[int, _Segment] = field(default_factory=dict)
    pending_bytes: int = 0


class _TcpReassembler:
    """Per connection and direction, the payload in sequence order; duplicates dropped."""

    MAX_PENDING = 1 << 20  # out-of-order bytes held before a gap is declared

    def __init__(self, stats: CaptureStats, ports: frozenset[int] | None) -> None:
        self.stats = stats
        self.ports = ports
        self.halves: dict[tuple[Any, Any], _Half] = {}
        self.streams = 0

    def segment(self, seg: _Segment, sniff: bool) -> Iterator[CapturedTelegram]:
        ports = self.ports or COLA_PORTS
        direction = "device" if seg.src[1] in ports else "client" if seg.dst[1] in ports else None
        key = (seg.src, seg.dst)
        if direction is None:
            if not sniff:
                return
            if key not in self.halves and seg.payload[:1] != b"\x02":
                return
            direction = "device" if seg.src[1] < seg.dst[1] else "client"
        half = self.halves.get(key)
        if half is not None and seg.syn and half.isn == seg.seq:
            self.stats.retransmitted_segments += 1  # a repeated SYN of the same connection
            return
        if half is None or (seg.syn and half.next_seq is not None):
            if half is not None:
                yield from half.framer.close(seg.time)
            half = _Half(_Framer(direction, self.streams))
            self.streams += 1
            self.halves[key] = half
        if seg.syn:
            half.isn = seg.seq
            half.next_seq = (seg.seq + 1) & 0xFFFFFFFF
            return
        if seg.rst or not seg.payload:
            return
        if half.next_seq is None:
            half.next_seq = seg.seq
        yield from self._accept(half, seg)

    def _accept(self, half: _Half, seg: _Segment) -> Iterator[CapturedTelegram]:
        assert half.next_seq is not None
        ahead = _seq_after(seg.seq, half.next_seq)
        data = seg.payload
        if ahead < 0:  # retransmission or overlap: keep only bytes beyond next_seq
            if -ahead >= len(data):
                self.stats.retransmitted_segments += 1
                return
            data = data[-ahead:]
            ahead = 0
        if ahead > 0:  # out of order: hold it
            if seg.seq not in half.pending:
                half.pending[seg.seq] = seg
                half.pending_bytes += len(data)
            else:
                self.stats.retransmitted_segments += 1
            if half.pending_bytes > self.MAX_PENDING:
                yield from self._skip_gap(half, seg.time)
            return
        half.next_seq = (half.next_seq + len(data)) & 0xFFFFFFFF
        yield from half.framer.feed(data, seg.time)
        yield from self._drain_pending(half, seg.time)

    def _drain_pending(self, half: _Half, t: float | None) -> Iterator[CapturedTelegram]:
        while half.pending:
            assert half.next_seq is not None
            ready = [s for s in half.pending if _seq_after(s, half.next_seq) <= 0]
            if not ready:
                return
            for s in ready:
                seg = half.pending.pop(s)
                half.pending_bytes -= len(seg.payload)
                over = -_seq_after(s, half.next_seq)
                if over < len(seg.payload):
                    data = seg.payload[over:]
                    half.next_seq = (half.next_seq + len(data)) & 0xFFFFFFFF
                    yield from half.framer.feed(data, t)

    def _skip_gap(self, half: _Half, t: float | None) -> Iterator[CapturedTelegram]:
        """Bytes missing from the capture: jump to the earliest held segment."""
        assert half.next_seq is not None
        first = min(half.pending, key=lambda s: _seq_after(s, half.next_seq or 0))
        missing = _seq_after(first, half.next_seq)
        self.stats.gaps += 1
        yield _issue(
            t,
            half.framer.direction or "device",
            f"{missing} bytes missing from the capture (TCP gap)",
            half.framer.conn.offset,
            half.framer.stream,
        )
        half.next_seq = first
        yield from self._drain_pending(half, t)

    def close(self, t: float | None) -> Iterator[CapturedTelegram]:
        for half in self.halves.values():
            while half.pending:
                yield from self._skip_gap(half, t)
            yield from half.framer.close(t)


def _read_pcap(
    path: Path, data: bytes, ports: frozenset[int] | None, stats: CaptureStats
) -> Iterator[CapturedTelegram]:
    packets = _pcapng_packets if data[:4] == _PCAPNG_SHB else _pcap_packets
    # first pass over the TCP segments: are there flows on the CoLa ports at all?
    segs: list[_Segment | CapturedTelegram] = []
    any_port = False
    want = ports or COLA_PORTS
    t_last: float | None = None
    for pkt in packets(data, path):
        if isinstance(pkt, str):
            segs.append(_issue(t_last, "device", f"{path.name}: {pkt}"))
            continue
        stats.packets += 1
        t_last = pkt.time
        ip = _ip_of(pkt.linktype, pkt.data)
        if ip is None:
            continue
        seg = _tcp_of(ip, pkt.time)
        if not isinstance(seg, _Segment):
            continue  # not a TCP segment we can use (fragments, truncated headers)
        if seg.src[1] in want or seg.dst[1] in want:
            any_port = True
        segs.append(seg)
    tcp = _TcpReassembler(stats, ports)
    for seg in segs:
        if isinstance(seg, CapturedTelegram):
            yield seg
            continue
        yield from tcp.segment(seg, sniff=not any_port)
    yield from tcp.close(t_last)


def _read_recording(path: Path) -> Iterator[CapturedTelegram]:
    framers = {"device": _Framer("device", 0), "client": _Framer("client", 1)}
    t: float | None = None
    for chunk in read_recording(path):
        t = chunk.time_ns / 1e9 if chunk.complete or chunk.time_ns else t
        if chunk.data:
            yield from framers[chunk.direction].feed(chunk.data, t)
        if not chunk.complete:
            yield _issue(t, chunk.direction, f"{path.name}: the recording ends inside a record")
    for f in framers.values():
        yield from f.close(t)


def detect_format(head: bytes) -> str:
    """``"pcapng"``, ``"pcap"``, ``"recording"``, ``"json"`` or ``"raw"`` from the first bytes."""
    if head[:4] == _PCAPNG_SHB:
        return "pcapng"
    if head[:4] in _PCAP_MAGICS:
        return "pcap"
    if is_recording(head):
        return "recording"
    stripped = head.lstrip(b" \t\r\n\xef\xbb\xbf")
    if stripped[:1] in (b"[", b"{"):
        return "json"
    return "raw"


def read_capture(
    path: str | Path,
    *,
    dedupe: bool = True,
    ports: Iterable[int] | None = None,
    stats: CaptureStats | None = None,
) -> Iterator[CapturedTelegram]:
    """Every telegram of the capture at ``path``, in stream order (format detected by content).

    ``dedupe`` drops retransmitted duplicates from pcapng.json captures (pcap/pcapng are
    deduplicated at the TCP level). ``ports``: the sensor's TCP ports in pcap/pcapng (default
    2111 and 2112; without any flow on them, every TCP flow whose payload starts with 02 is
    read). ``stats`` is filled in as reading goes.
    """
    p = Path(path)
    st = stats if stats is not None else CaptureStats()
    fmt = st.format = detect_format(read_bytes(p, 64))  # a directory fails here (IsADirectoryError)
    portset = frozenset(ports) if ports is not None else None
    if fmt in ("pcap", "pcapng"):
        source: Iterator[CapturedTelegram] = _read_pcap(p, read_bytes(p), portset, st)
    elif fmt == "recording":
        source = _read_recording(p)
    elif fmt == "json":
        source = _read_json(p, dedupe, st)
    else:
        source = _read_raw(p)
    for item in source:
        if item.is_issue:
            st.issues += 1
        else:
            st.telegrams += 1
        yield item


def read_scans(path: str | Path, **kwargs: Any) -> Iterator[tuple[CapturedTelegram, ScanData]]:
    """``(item, ScanData)`` for every LMDscandata telegram (``sSN`` or ``sRA``) of a capture."""
    for item in read_capture(path, **kwargs):
        tel = item.telegram
        if (
            isinstance(tel, Telegram)
            and tel.name == "LMDscandata"
            and tel.kind in ("sSN", "sRA")
            and tel.args
            and isinstance(tel.args[0], ScanData)
        ):
            yield item, tel.args[0]


# --- scans in SI units ----------------------------------------------------------------------------


def laser_scan_of(data: ScanData, stamp: float | None) -> LaserScan | None:
    """The :class:`~driver.captures.base.LaserScan` of one LMDscandata telegram's data, or
    ``None`` when it has no distance channel.

    ``ranges`` ``(N,)`` float32 m: DIST1 (else the first DIST channel) raw * scale / 1000 +
    offset, raw 0 (no echo) -> NaN; ``angles`` ``(N,)`` float64 rad in the sensor frame: device
    angle ``start_angle / 10000 + i * step / 10000`` deg minus 90 deg.
    """
    dist = data.channel("DIST1") or next(
        (c for c in data.channels16 if c.name.startswith("DIST")), None
    )
    if dist is None:
        return None
    raw = np.asarray(dist.values)
    ranges = (raw * (float(dist.scale) / 1000.0) + float(dist.offset) / 1000.0).astype(np.float32)
    ranges[raw == 0] = np.nan
    step = math.radians(dist.step / 10000.0)
    start = math.radians(dist.start_angle / 10000.0 - 90.0)
    rssi = data.channel("RSSI1")
    intensities = (
        np.asarray(rssi.values, dtype=np.float32)
        if rssi is not None and len(rssi.values) == raw.shape[0]
        else None
    )
    return LaserScan(
        ranges, beam_angles(start, step, raw.shape[0]), stamp, intensities, "LMDscandata"
    )


def read_cola_scans(path: Path, stats: ScanReadStats) -> Iterator[LaserScan]:
    """Every LMDscandata scan of a CoLa capture (any format :func:`read_capture` reads); a
    stretch that cannot be framed or decoded is counted in ``stats.skipped``."""
    st = CaptureStats()
    for item in read_capture(path, stats=st):
        tel = item.telegram
        if isinstance(tel, ProtocolIssue):
            stats.skip(f"{tel.error}")
            continue
        if tel.name != "LMDscandata" or len(tel.args) != 1 or not isinstance(tel.args[0], ScanData):
            continue
        scan = laser_scan_of(tel.args[0], item.time)
        if scan is None:
            stats.skip("an LMDscandata telegram without a DIST channel")
            continue
        yield scan
    stats.format = f"CoLa {st.format}"
