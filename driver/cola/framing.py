"""The sans-IO CoLa connection: bytes in -> telegrams out, telegrams in -> bytes out.

One :class:`ColaConnection` per TCP connection (h11-style). The dialect is detected per telegram;
the stream rules of cola-lms1xx.md 8.1 apply:

* a bounded receive buffer with an offset pointer (compacted in place, never copied per frame);
* bytes outside a frame are garbage: skipped, counted, reported as one :class:`ProtocolIssue`
  per stretch, a long stretch once per :data:`MAX_STRETCH` bytes (so junk that never forms a
  frame is reported while it comes); :attr:`ColaConnection.garbage_pending` and
  :attr:`ColaConnection.unframed` are the bytes not yet reported either way;
* CoLa-B: a LEN of 0 or above 64 KiB drops one byte and rescans; a good frame is consumed by its
  length (payloads do contain ``02 02 02 02``); a frame failing its XOR is reported and dropped,
  decoding resumes at its declared end when ``02 02 02 02`` follows there, else at the next
  plausible ``02 02 02 02`` after its first byte (so a real header overlapping a bogus one is
  found), looking only for CoLa-B headers up to its declared end; a candidate must have a sane
  LEN and a payload starting ``s[A-Z][A-Z] `` or ``sFA``. A frame cut by the end of the stream
  is handled the same way;
* CoLa-A: bytes 0x20..0x7E between ``02`` and ``03``; a new ``02`` restarts; 64 KiB bound.

A well-framed telegram whose arguments fail their layout becomes a ProtocolIssue carrying a
:class:`~driver.errors.DecodeError` and the frame bytes, never a half-decoded telegram.
"""

from __future__ import annotations

import re
import struct
from collections import deque
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from driver.cola.layouts import decode_payload, encode_payload
from driver.cola.telegram import ALL_KINDS, DEVICE_KINDS, REQUEST_KINDS, Dialect, Role, Telegram
from driver.errors import DecodeError, FramingError, LocalProtocolError, RemoteProtocolError

#: The largest CoLa-B LEN and CoLa-A telegram accepted (real frames reach 10 123 bytes).
MAX_FRAME = 64 * 1024
#: At most this many skipped bytes are kept in :attr:`ProtocolIssue.raw`.
MAX_RAW_KEPT = 64 * 1024
#: A garbage stretch is reported once it reaches this many bytes, and goes on as a new one: a
#: stream of junk with no frame start is seen while it comes (the same issues however the
#: bytes are split into reads)
MAX_STRETCH = 64 * 1024

_B_HEADER = b"\x02\x02\x02\x02"
_LEN = struct.Struct(">I")
_NOT_PRINTABLE = re.compile(rb"[^\x20-\x7e]")
_PRINTABLE = bytes(range(0x20, 0x7F))
_PLAUSIBLE_B = re.compile(rb"s[A-Z][A-Z] |sFA")


class NEED_DATA:
    """Sentinel from :meth:`ColaConnection.next_event`: feed more bytes."""


class EOF:
    """Sentinel from :meth:`ColaConnection.next_event`: the stream ended and is drained."""


@dataclass(frozen=True)
class ProtocolIssue:
    """A stretch of the stream that was skipped; the stream goes on.

    ``offset`` is the stream offset (bytes since the connection began) where it starts,
    ``length`` the bytes skipped, ``raw`` the skipped bytes (at most 64 KiB kept). A well-framed
    telegram whose payload did not decode also has its ``dialect`` and ``payload`` (the bytes
    between the framing: ``sRN Name args`` in CoLa-A text or CoLa-B binary); a stretch that is
    not a frame has neither.
    """

    offset: int
    length: int
    error: RemoteProtocolError
    raw: bytes
    dialect: Dialect | None = None
    payload: bytes | None = None


@dataclass
class CodecStats:
    """Cumulative counters of one connection."""

    frames_a: int = 0
    frames_b: int = 0
    garbage_bytes: int = 0
    bad_checksums: int = 0
    bad_lengths: int = 0
    decode_errors: int = 0
    overflows: int = 0
    truncated: int = 0


_xor_reduce = np.bitwise_xor.reduce
_U8 = np.dtype(np.uint8)


def xor8(data: bytes) -> int:
    """XOR of all bytes of ``data`` (a numpy reduce over a ``frombuffer`` view)."""
    if len(data) < 32:
        x = 0
        for b in data:
            x ^= b
        return x
    return int(_xor_reduce(np.frombuffer(data, _U8)))


def frame_b(payload: bytes) -> bytes:
    """Wrap a CoLa-B payload: ``02020202`` + LEN + payload + XOR."""
    if not payload or len(payload) > MAX_FRAME:
        raise LocalProtocolError(f"CoLa-B payload of {len(payload)} bytes")
    return b"".join((_B_HEADER, _LEN.pack(len(payload)), payload, bytes((xor8(payload),))))


def frame_a(payload: bytes) -> bytes:
    """Wrap a CoLa-A payload in STX .. ETX."""
    if len(payload) > MAX_FRAME or _NOT_PRINTABLE.search(payload):
        raise LocalProtocolError("CoLa-A payload must be printable ASCII up to 64 KiB")
    return b"\x02" + payload + b"\x03"


def encode_telegram(telegram: Telegram, dialect: Dialect) -> bytes:
    """The complete frame of ``telegram`` in ``dialect``."""
    payload = encode_payload(telegram, dialect)
    return frame_b(payload) if dialect is Dialect.B else frame_a(payload)


class ColaConnection:
    """Sans-IO CoLa for one connection; ``role`` says which telegram kinds are parsed.

    ``max_buffer`` bounds the bytes held unparsed (a chunk larger than that is parsed before
    anything is dropped); ``keep_frames`` makes :attr:`last_frame` carry the exact bytes of
    every telegram (capture readers use it).
    """

    def __init__(self, role: Role, *, max_buffer: int = 1 << 20, keep_frames: bool = False) -> None:
        if max_buffer < MAX_FRAME + 16:
            raise ValueError(f"max_buffer must hold the largest frame ({MAX_FRAME + 16} bytes)")
        self.role = role
        self.max_buffer = max_buffer
        self._keep_frames = keep_frames
        self.stats = CodecStats()
        self._buf = bytearray()
        self._pos = 0  # next unparsed byte in _buf
        self._base = 0  # stream offset of _buf[0]
        self._eof = False
        # (event, stream offset, frame bytes) not yet returned by next_event
        self._pending: deque[tuple[Telegram | ProtocolIssue, int, bytes]] = deque()
        #: stream offset and exact bytes of the frame (or skipped stretch) of the event that
        #: :meth:`next_event` returned last (frame bytes of telegrams only with keep_frames)
        self.last_offset = 0
        self.last_frame = b""
        # garbage stretch being accumulated: start offset, length, kept bytes
        self._g_start = -1
        self._g_len = 0
        self._g_raw = bytearray()
        self._g_reason = ""
        self._b_only_until = -1  # absolute offset: before it only CoLa-B headers are candidates
        self._a_scanned = 0  # absolute offset up to which a pending CoLa-A candidate is checked
        #: the kinds parsed: a client's peer sends device kinds, a device's requests
        self._accept = {Role.CLIENT: DEVICE_KINDS, Role.DEVICE: REQUEST_KINDS}.get(role, ALL_KINDS)

    # --- input ----------------------------------------------------------------------------

    @property
    def offset(self) -> int:
        """Stream offset of the next unparsed byte."""
        return self._base + self._pos

    @property
    def buffered(self) -> int:
        """Bytes received but not yet parsed."""
        return len(self._buf) - self._pos

    @property
    def garbage_pending(self) -> int:
        """Bytes of the garbage stretch being skipped now and not yet reported as a
        :class:`ProtocolIssue` (one is reported when a frame start or EOF closes the stretch;
        they are already in ``stats.garbage_bytes``)."""
        return self._g_len

    @property
    def unframed(self) -> int:
        """Bytes received that are neither a telegram nor skipped yet: a frame that has begun
        and not ended (a CoLa-A telegram waiting for its ETX, a CoLa-B frame for its LEN)."""
        return len(self._buf) - self._pos

    def receive_data(self, data: bytes | bytearray | memoryview) -> None:
        """Feed received bytes; ``b""`` means the peer closed (EOF)."""
        if not data:
            self._eof = True
            return
        if self._eof:
            raise LocalProtocolError("receive_data after EOF")
        buf = self._buf
        if self._pos and (self._pos >= 65536 or self._pos * 2 >= len(buf)):
            del buf[: self._pos]
            self._base += self._pos
            self._pos = 0
        buf += data
        if len(buf) - self._pos > self.max_buffer:
            # parse what is complete first (events queue up); only bytes that still cannot be
            # framed count against the bound
            self._parse_all()
            over = len(buf) - self._pos - self.max_buffer
            if over > 0:
                self._overflow(over)

    def _parse_all(self) -> None:
        """Parse every complete frame now, queueing the events."""
        while True:
            before = (self._pos, len(self._pending))
            self._parse(force=True)
            if (self._pos, len(self._pending)) == before:
                return

    def _overflow(self, over: int) -> None:
        """The buffer is full without a complete frame: drop to the next 02 past ``over``."""
        self._flush_garbage()
        buf, pos = self._buf, self._pos
        cut = buf.find(b"\x02", pos + over)
        if cut < 0:
            cut = len(buf)
        n = cut - pos
        self.stats.overflows += 1
        self.stats.garbage_bytes += n
        self._push_issue(
            ProtocolIssue(
                self._base + pos,
                n,
                FramingError(f"receive buffer overflow: {n} bytes dropped"),
                bytes(buf[pos : pos + min(n, MAX_RAW_KEPT)]),
            )
        )
        self._pos = cut
        self._a_scanned = 0

    # --- output ---------------------------------------------------------------------------

    def send(self, telegram: Telegram, dialect: Dialect) -> bytes:
        """The frame bytes to write for ``telegram``; checks it suits our role."""
        if self.role is Role.CLIENT and telegram.kind not in REQUEST_KINDS:
            raise LocalProtocolError(f"a client does not send {telegram.kind}")
        if self.role is Role.DEVICE and telegram.kind not in DEVICE_KINDS:
            raise LocalProtocolError(f"a device does not send {telegram.kind}")
        return encode_telegram(telegram, dialect)

    # --- events ---------------------------------------------------------------------------

    def events(self) -> Iterator[Telegram | ProtocolIssue]:
        """Every telegram and issue available now."""
        while True:
            ev = self.next_event()
            if ev is NEED_DATA or ev is EOF:
                return
            yield ev  # type: ignore[misc]

    def next_event(self) -> Telegram | ProtocolIssue | type[NEED_DATA] | type[EOF]:
        """The next telegram or issue, or ``NEED_DATA`` / ``EOF``."""
        if not self._pending:
            self._parse()
            if not self._pending:
                return EOF if self._eof else NEED_DATA
        ev, self.last_offset, self.last_frame = self._pending.popleft()
        return ev

    # --- garbage bookkeeping ------------------------------------------------------------------

    def _garbage(self, start: int, stop: int, reason: str = "garbage") -> None:
        """Mark buf[start:stop] skipped (merged into the current stretch; a stretch that
        reaches :data:`MAX_STRETCH` bytes is reported and a new one begins)."""
        while stop > start:
            astart = self._base + start
            if self._g_start >= 0 and self._g_start + self._g_len != astart:
                self._flush_garbage()
            cut = min(stop, start + MAX_STRETCH - self._g_len)
            self._garbage_part(start, cut, reason)
            if self._g_len >= MAX_STRETCH:
                self._flush_garbage()
            start = cut

    def _garbage_part(self, start: int, stop: int, reason: str) -> None:
        n = stop - start
        astart = self._base + start
        if self._g_start < 0:
            self._g_start = astart
            self._g_reason = reason
        self._g_len += n
        keep = MAX_RAW_KEPT - len(self._g_raw)
        if keep > 0:
            self._g_raw += self._buf[start : start + min(n, keep)]
        self.stats.garbage_bytes += n

    def _flush_garbage(self) -> None:
        if self._g_start < 0:
            return
        why = self._g_reason
        msg = f"{self._g_len} bytes of garbage skipped" if why == "garbage" else why
        self._push_issue(
            ProtocolIssue(self._g_start, self._g_len, FramingError(msg), bytes(self._g_raw))
        )
        self._g_start = -1
        self._g_len = 0
        self._g_raw = bytearray()
        self._g_reason = ""

    # --- the parser -------------------------------------------------------------------------

    def _parse(self, force: bool = False) -> None:
        """Advance until one event is pending (``force``: as far as possible) or data is needed."""
        buf = self._buf
        pos = self._pos
        # fast path: a complete, good CoLa-B frame right at the read position
        if (
            self._g_start < 0
            and self._b_only_until < 0
            and buf.startswith(_B_HEADER, pos)
            and len(buf) - pos >= 9
        ):
            length = _LEN.unpack_from(buf, pos + 4)[0]
            end = pos + 9 + length
            if 0 < length <= MAX_FRAME and end <= len(buf):
                payload = bytes(buf[pos + 8 : end - 1])
                if xor8(payload) == buf[end - 1]:
                    self.stats.frames_b += 1
                    self._pos = end
                    self._emit(payload, Dialect.B, pos, end)
                    return
        while force or not self._pending:
            pos = self._pos
            n = len(buf)
            if pos >= n:
                if self._eof:
                    self._flush_garbage()
                return
            b_only = self._base + pos < self._b_only_until
            if b_only:
                i = buf.find(_B_HEADER, pos)
                if i < 0 or self._base + i >= self._b_only_until:
                    # no header inside the window: skip to its end (or what we have)
                    stop = min(n, self._b_only_until - self._base)
                    if i >= 0:
                        stop = min(stop, i)
                    if stop >= n and not self._eof:
                        stop = max(pos, n - 3)  # a header may straddle the end
                        self._garbage(pos, stop)
                        self._pos = stop
                        return
                    self._garbage(pos, stop)
                    self._pos = stop
                    if stop >= self._b_only_until - self._base:
                        self._b_only_until = -1
                    continue
            else:
                i = buf.find(b"\x02", pos)
                if i < 0:
                    self._garbage(pos, n)
                    self._pos = n
                    continue
            if i > pos:
                self._garbage(pos, i)
                self._pos = pos = i
            # buf[i] == 0x02: a candidate frame
            if i + 1 >= n:
                if self._eof:
                    self._truncated(i, n)
                return
            if buf[i + 1] == 0x02:
                if not self._try_b(i, b_only):
                    return
            elif 0x20 <= buf[i + 1] <= 0x7E:
                if not self._try_a(i):
                    return
            else:
                self._skip_byte(i)

    def _skip_byte(self, i: int) -> bool:
        """``buf[i]`` starts no frame: skip it as garbage (True: parsing goes on)."""
        self._garbage(i, i + 1)
        self._pos = i + 1
        return True

    def _truncated(self, i: int, n: int) -> None:
        self.stats.truncated += 1
        self._garbage(i, n, f"truncated frame at end of stream ({n - i} bytes)")
        self._flush_garbage()
        self._pos = n

    def _try_b(self, i: int, resync: bool) -> bool:
        """Handle a candidate ``02 02`` at ``i``. False when more data is needed."""
        buf = self._buf
        n = len(buf)
        have = n - i
        if have < 8:
            k = min(have, 4)
            if buf[i : i + k] != _B_HEADER[:k]:
                return self._skip_byte(i)
            if self._eof:
                self._truncated(i, n)
                return True
            return False
        if not buf.startswith(_B_HEADER, i):
            return self._skip_byte(i)
        length = _LEN.unpack_from(buf, i + 4)[0]
        if length == 0 or length > MAX_FRAME:
            self.stats.bad_lengths += 1
            return self._skip_byte(i)
        # plausibility of the payload start (real payloads start "sXX " or are "sFA" + u16);
        # only candidates found while resyncing after a bad checksum are rejected on it
        if resync:
            need = min(4, length)
            if n - (i + 8) < need:
                if self._eof:
                    self._truncated(i, n)
                    return True
                return False
            if not _PLAUSIBLE_B.match(buf, i + 8, i + 8 + need):
                return self._skip_byte(i)
        end = i + 8 + length + 1
        if end > n:
            if self._eof:
                # the stream ended inside the frame: drop its header, look for frames inside
                self.stats.truncated += 1
                self._garbage(i, i + 1, f"truncated CoLa-B frame (LEN {length}) at end of stream")
                self._flush_garbage()
                self._pos = i + 1  # a good header may start inside this one
                self._b_only_until = self._base + end
                return True
            return False
        payload = bytes(buf[i + 8 : end - 1])
        crc = buf[end - 1]
        computed = xor8(payload)
        if computed != crc:
            if buf[end : end + 4] == _B_HEADER or (end >= n and self._eof):
                stop = end
            elif end + 4 > n and not self._eof and buf[end:n] == _B_HEADER[: n - end]:
                return False  # cannot tell yet whether a header follows the declared end
            else:
                stop = i + 1  # a good header may start inside this one (a cut frame)
                self._b_only_until = self._base + end
            self.stats.bad_checksums += 1
            self._flush_garbage()
            self._push_issue(
                ProtocolIssue(
                    self._base + i,
                    stop - i,
                    FramingError(
                        f"CoLa-B checksum mismatch (LEN {length}, "
                        f"got {crc:02X}, computed {computed:02X})"
                    ),
                    bytes(buf[i : i + min(end - i, MAX_RAW_KEPT)]),
                )
            )
            self._pos = stop
            return True
        self._flush_garbage()
        self._b_only_until = -1
        self.stats.frames_b += 1
        self._pos = end
        self._emit(payload, Dialect.B, i, end)
        return True

    def _try_a(self, i: int) -> bool:
        """Handle a candidate ``02 <printable>`` at ``i``. False when more data is needed."""
        buf = self._buf
        n = len(buf)
        start = max(i + 1, self._a_scanned - self._base)
        limit = min(n, i + 2 + MAX_FRAME)
        k = buf.find(b"\x03", start, limit)
        if k >= 0:
            # the usual case, a whole telegram: printable up to the first ETX (one translate
            # instead of the regex scan; cheaper on a cold cache)
            payload = bytes(buf[i + 1 : k])
            if not payload.translate(None, _PRINTABLE):
                self._a_scanned = 0
                self._frame_a(payload, i, k)
                return True
        m = _NOT_PRINTABLE.search(buf, start, limit)
        if m is None:
            if limit - i >= MAX_FRAME + 2:
                self.stats.overflows += 1
                self._garbage(i, limit, f"CoLa-A telegram longer than {MAX_FRAME} bytes")
                self._pos = limit
                self._a_scanned = 0
                return True
            if self._eof:
                self._a_scanned = 0
                self._truncated(i, n)
                return True
            self._a_scanned = self._base + n
            return False
        self._a_scanned = 0
        k = m.start()
        c = buf[k]
        if c == 0x03:
            self._frame_a(bytes(buf[i + 1 : k]), i, k)
        elif c == 0x02:
            self._garbage(i, k)  # a new STX restarts the telegram there
            self._pos = k
        else:
            self._garbage(i, k + 1)
            self._pos = k + 1
        return True

    def _frame_a(self, payload: bytes, i: int, k: int) -> None:
        """The CoLa-A telegram ``payload`` from its STX at ``i`` to its ETX at ``k``."""
        self._flush_garbage()
        self.stats.frames_a += 1
        self._pos = k + 1
        self._emit(payload, Dialect.A, i, k + 1)

    def _emit(self, payload: bytes, dialect: Dialect, start: int, stop: int) -> None:
        try:
            tel = decode_payload(payload, dialect)
            if tel.kind not in self._accept:
                raise DecodeError(f"{tel.kind} is not expected by a {self.role.value}")
        except DecodeError as exc:
            self.stats.decode_errors += 1
            raw = bytes(self._buf[start:stop])
            self._push_issue(
                ProtocolIssue(self._base + start, stop - start, exc, raw, dialect, bytes(payload))
            )
            return
        self._pending.append(
            (tel, self._base + start, bytes(self._buf[start:stop]) if self._keep_frames else b"")
        )

    def _push_issue(self, issue: ProtocolIssue) -> None:
        self._pending.append((issue, issue.offset, issue.raw))
