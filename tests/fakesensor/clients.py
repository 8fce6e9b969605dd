"""Third-party LMS1xx clients replayed as raw-socket scripts: their start-up requests byte for byte,
in their order, with their gaps, read patterns, timeouts and reactions (cola-lms1xx.md 6.1-6.4,
Appendix B).

Each ``run_*`` function makes ONE connection, like the client's first connect, and returns the
scans it streamed; wherever the real client would give up on that connection (disconnect, retry,
re-initialise, block) it raises :class:`NotStreaming` with the reason instead. Where a client
blocks without a timeout (clearpath's ``read``), the script waits :data:`GUARD_S` and calls that a
failure too.
"""

from __future__ import annotations

import socket
import time
from collections.abc import Callable

from driver.cola import ColaConnection, Role, Telegram

#: How long a script waits where the real client would wait forever or for minutes (s).
GUARD_S = 5.0


class NotStreaming(AssertionError):
    """The client would not stream on this connection (the reason says what it would do)."""


def stx(text: str) -> bytes:
    """A CoLa-A frame."""
    return b"\x02" + text.encode() + b"\x03"


def _connect(port: int, timeout: float) -> socket.socket:
    try:
        sock = socket.create_connection(("127.0.0.1", port), timeout=timeout)
    except OSError as exc:
        raise NotStreaming(f"connect failed: {exc}") from exc
    sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    return sock


def _decode(frame: bytes) -> Telegram | None:
    c = ColaConnection(Role.CLIENT)
    c.receive_data(frame)
    events = [e for e in c.events() if isinstance(e, Telegram)]
    return events[0] if len(events) == 1 else None


# --- clearpath LMS1xx: 6.1 ---------------------------------------------------------------------

#: clearpath's start-up requests (ROS1 and ROS2 nodes), in order.
CLEARPATH_REQUESTS = (
    "sMN SetAccessMode 03 F4724744",
    "sRN LMPscancfg",
    "sRN LMPoutputRange",
    "sWN LMDscandatacfg 01 00 1 1 0 00 00 0 0 0 0 +1",
    "sMN LMCstartmeas",
    "sRN STlms",
    "sMN Run",
    "sEN LMDscandata 1",
)
#: What clearpath sends when its node exits.
CLEARPATH_STOP = ("sEN LMDscandata 0", "sMN LMCstopmeas")
#: clearpath's getScanData waits "a total of up to 100ms" for a whole scan (s).
CLEARPATH_SCAN_TIMEOUT_S = 0.1


def run_clearpath(port: int, *, ros: int, scans: int = 50) -> list[Telegram]:
    """clearpath's ROS1 (``ros=1``: checks 5000 Hz, sleeps 1 s after STlms) or ROS2 node."""
    sock = _connect(port, GUARD_S)
    try:
        for request in CLEARPATH_REQUESTS:
            if request == "sMN Run" and ros == 1:
                time.sleep(1.0)
            sock.sendall(stx(request))
            # login: silence -> it re-sends every 1.0 s; later: a blocking read without timeout
            sock.settimeout(1.0 if "SetAccessMode" in request else GUARD_S)
            try:
                got = sock.recv(100)  # ONE read(fd, buf, 100) per answer
            except TimeoutError:
                raise NotStreaming(f"no answer to {request!r}") from None
            if not (got.startswith(b"\x02") and got.count(b"\x03") >= 1):
                raise NotStreaming(f"{request!r}: not one whole answer in one read: {got!r}")
            answer = got[: got.index(b"\x03") + 1]  # the rest of that read is lost
            if request == "sEN LMDscandata 1":
                if answer != stx("sEA LMDscandata 1"):
                    raise NotStreaming(f"sEN answered {answer!r}")
                continue
            if b"\x03" in got[len(answer) :] or len(got) >= 100:
                raise NotStreaming(f"{request!r}: merged or cut answer {got!r}")
            tokens = answer[1:-1].split(b" ")
            if request == "sRN LMPscancfg" and ros == 1 and int(tokens[2], 16) != 0x1388:
                raise NotStreaming(f"LMPscancfg {answer!r}: not 5000 Hz, ROS1 reconnects")
            if request == "sRN STlms" and not (
                answer.startswith(b"\x02sRA STlms ") and int(answer[10:].split()[0]) == 7
            ):
                raise NotStreaming(f"STlms {answer!r}: not 7, it disconnects and retries in 1 s")
        got_scans = _clearpath_scans(sock, scans)
        for request in CLEARPATH_STOP:  # on exit (noetic): the device is left stopped
            sock.sendall(stx(request))
        return got_scans
    finally:
        sock.close()


def _clearpath_scans(sock: socket.socket, n: int) -> list[Telegram]:
    out: list[Telegram] = []
    buf = b""
    while len(out) < n:
        deadline = time.monotonic() + CLEARPATH_SCAN_TIMEOUT_S  # one getScanData() call
        while True:
            if b"\x02" in buf and b"\x03" in buf[buf.index(b"\x02") :]:
                start = buf.index(b"\x02")
                end = buf.index(b"\x03", start) + 1
                frame, buf = buf[start:end], buf[end:]
                tokens = frame[1:-1].split(b" ")
                if tokens[:2] != [b"sSN", b"LMDscandata"]:
                    continue
                tel = _decode(frame)
                if tel is None or tokens[20] != b"DIST1" or int(tokens[25], 16) > 1082:
                    raise NotStreaming(f"a scan clearpath cannot parse: {frame[:80]!r}")
                out.append(tel)
                break
            left = deadline - time.monotonic()
            if left <= 0:
                raise NotStreaming(
                    f"Laser timed out on delivering scan {len(out) + 1}: it re-initialises"
                )
            sock.settimeout(left)
            try:
                data = sock.recv(65536)
            except TimeoutError:
                continue
            if not data:
                raise NotStreaming("the device closed the connection")
            buf += data
    return out


# --- sick_scan_xd: 6.2, Appendix B -----------------------------------------------------------


def sum_xor(payload: bytes) -> int:
    """The CoLa-B checksum (XOR) of a payload."""
    x = 0
    for ch in payload:
        x ^= ch
    return x


_B_FIELD = "020202020000000c73524e206669656c64"
#: sick_scan_xd's CoLa-B start-up up to Run: (request frame hex, gap s after the previous answer).
SICK_SCAN_XD_B = (
    ("020202020000001173524e205343646576696365737461746530", 0.0002),  # probe
    ("0202020200000017734d4e205365744163636573734d6f64652003f4724744b3", 0.2),
    ("020202020000000f73574e204549487374436f6c61200109", 0.2),  # EIHstCola 01
    ("020202020000001373524e204669726d7761726556657273696f6e24", 0.2),
    ("020202020000001173524e205343646576696365737461746530", 0.2),
    ("020202020000000a73524e204f446f70726841", 0.2),  # ODoprh
    ("020202020000000a73524e204f447077726352", 0.2),  # ODpwrc
    ("020202020000001073524e204c6f636174696f6e4e616d6555", 0.2),
    ("020202020000001273524e204c4d506f757470757452616e67655e", 0.0),
    ("020202020000002173574e204c4d506f757470757452616e676520000100001388fff922330022550d8c", 0.0),
    ("020202020000001273524e204c4d506f757470757452616e67655e", 0.0),
    *(
        (_B_FIELD + f"{i:03d}".encode().hex() + f"{sum_xor(f'sRN field{i:03d}'.encode()):02x}", 0.0)
        for i in range(30)
    ),
    ("020202020000001173524e204c4944696e70757473746174650f", 0.0),
    ("020202020000002073574e204c4d447363616e64617461636667200100000000000000000001000143", 0.0),
    ("020202020000001273524e204c4d447363616e6461746163666767", 0.0),
    (
        "0202020200000025734d4e206d4c4d507365747363616e6366672000001388000100001388"
        "fff922300022551021",
        0.0,
    ),
    ("020202020000000e73524e204c4d507363616e63666763", 0.0),
    ("020202020000000c73454e204c4645726563200142", 0.0),
    ("020202020000001473454e204c49446f75747075747374617465200150", 0.0),
    ("020202020000001373454e204c4944696e7075747374617465200139", 0.0),
    ("0202020200000010734d4e204c4d4373746172746d65617368", 0.0),
    ("0202020200000007734d4e2052756e19", 0.0),
)
SICK_B_DEVICESTATE = bytes.fromhex("020202020000001173524e205343646576696365737461746530")
SICK_B_SUBSCRIBE = bytes.fromhex("020202020000001173454e204c4d447363616e64617461200133")

#: The same start-up in CoLa-A (use_binary_protocol:=false), with its backslash bug.
SICK_SCAN_XD_A = (
    ("sRN SCdevicestate", 0.0002),
    ("sMN SetAccessMode 3 F4724744", 0.2),
    ("sWN EIHstCola 0", 0.2),
    ("sRN FirmwareVersion", 0.2),
    ("sRN SCdevicestate", 0.2),
    ("sRN ODoprh", 0.2),
    ("sRN ODpwrc", 0.2),
    ("sRN LocationName", 0.2),
    ("sRN LMPoutputRange", 0.0),
    ("sWN LMPoutputRange 1 1388 FFF92233 22550D", 0.0),
    ("sRN LMPoutputRange", 0.0),
    *((f"sRN field{i:03d}", 0.0) for i in range(30)),
    ("sRN LIDinputstate", 0.0),
    ("sWN LMDscandatacfg 1 0 0 0 0 0 0 0 0 0 1 1", 0.0),
    ("sRN LMDscandatacfg", 0.0),
    (
        "sMN mLMPsetscancfg "
        + "".join(f"\\x{v:02x}" for v in bytes.fromhex("00001388000100001388fff9223000225510")),
        0.0,
    ),
    ("sRN LMPscancfg", 0.0),
    ("sEN LFErec 1", 0.0),
    ("sEN LIDoutputstate 1", 0.0),
    ("sEN LIDinputstate 1", 0.0),
    ("sMN LMCstartmeas", 0.0),
    ("sMN Run", 0.0),
)


class _Frames:
    """sick_scan_xd's buffered reader: whole frames of one dialect, in arrival order."""

    def __init__(self, sock: socket.socket, binary: bool) -> None:
        self.sock, self.binary, self.buf = sock, binary, b""

    def next(self, timeout: float) -> bytes:
        deadline = time.monotonic() + timeout
        while True:
            frame = self._split()
            if frame is not None:
                return frame
            left = deadline - time.monotonic()
            if left <= 0:
                raise TimeoutError
            self.sock.settimeout(left)
            data = self.sock.recv(65536)
            if not data:
                raise NotStreaming("the device closed the connection")
            self.buf += data

    def _split(self) -> bytes | None:
        if self.binary:
            if len(self.buf) < 8:
                return None
            n = 9 + int.from_bytes(self.buf[4:8], "big")
            if len(self.buf) < n:
                return None
            frame, self.buf = self.buf[:n], self.buf[n:]
            if sum_xor(frame[8:-1]) != frame[-1]:
                raise NotStreaming(f"CoLa-B checksum error in {frame[:40].hex()}")
            return frame
        if b"\x03" not in self.buf:
            return None
        end = self.buf.index(b"\x03") + 1
        frame, self.buf = self.buf[:end], self.buf[end:]
        return frame

    def answer(self, timeout: float) -> bytes:
        """The next frame that is not an event (payload only)."""
        while True:
            frame = self.next(timeout)
            payload = frame[8:-1] if self.binary else frame[1:-1]
            if not payload.startswith(b"sSN "):
                return payload


def _request_name(request: bytes, binary: bool) -> bytes:
    payload = request[8:-1] if binary else request[1:-1]
    return payload.split(b" ")[1]


def run_sick_scan_xd(port: int, *, binary: bool = True, scans: int = 50) -> list[Telegram]:
    """sick_scan_xd 3.9.0, ``sick_lms_1xx.launch`` (CoLa-B on 2112, or CoLa-A)."""
    sock = _connect(port, GUARD_S)
    reader = _Frames(sock, binary)
    steps: list[tuple[bytes, float]] = (
        [(bytes.fromhex(h), gap) for h, gap in SICK_SCAN_XD_B]
        if binary
        else [(stx(t), gap) for t, gap in SICK_SCAN_XD_A]
    )
    try:
        for k, (request, gap) in enumerate(steps):
            time.sleep(gap)
            name = _request_name(request, binary)
            sock.sendall(request)
            try:  # the probe: 5 s, then it tries the other dialect; start-up reads: 120 s
                payload = reader.answer(5.0 if k == 0 else GUARD_S)
            except TimeoutError:
                raise NotStreaming(f"no answer to {request[:40]!r}") from None
            bug = name == b"mLMPsetscancfg" and not binary  # it warns about the sFA, goes on
            kind = payload.split(b" ")[0]
            if kind == b"sFA" and not bug:
                raise NotStreaming(f"sFA to {name!r}: {payload!r}")
            if not bug and payload.split(b" ")[1] != name:
                raise NotStreaming(f"answer mismatch for {name!r}: {payload!r}")
        _wait_device_ready(sock, reader, binary)
        sock.sendall(SICK_B_SUBSCRIBE if binary else stx("sEN LMDscandata 1"))
        if not reader.answer(GUARD_S).startswith(b"sEA LMDscandata"):
            raise NotStreaming("sEN LMDscandata not acknowledged")
        return _scans(reader, scans, timeout=5.0, who="sick_scan_xd: read timeout, reconnect")
    finally:
        sock.close()


def _wait_device_ready(sock: socket.socket, reader: _Frames, binary: bool) -> None:
    """After Run: SCdevicestate at once, then every 1 s until 1, at most 45 times."""
    for _ in range(45):
        sock.sendall(SICK_B_DEVICESTATE if binary else stx("sRN SCdevicestate"))
        payload = reader.answer(GUARD_S)
        state = payload[-1] if binary else int(payload.split(b" ")[-1], 16)
        if state == 1:
            return
        time.sleep(1.0)
    raise NotStreaming("TIMEOUT WHILE STARTING SCANNER: SCdevicestate never 1")


def _scans(reader: _Frames, n: int, *, timeout: float, who: str) -> list[Telegram]:
    out: list[Telegram] = []
    while len(out) < n:
        try:
            frame = reader.next(timeout)
        except TimeoutError:
            raise NotStreaming(f"{who} (after {len(out)} scans)") from None
        tel = _decode(frame)
        if tel is not None and tel.command == "sSN LMDscandata":
            out.append(tel)
    return out


# --- sicktoolbox SickLMS1xx: 6.4 ---------------------------------------------------------------

#: sicktoolbox's start-up: the order is its code's; the scan configuration values are ours.
SICKTOOLBOX_REQUESTS = (
    "sRN LMPscancfg",
    "sMN SetAccessMode 03 F4724744",
    "sMN mLMPsetscancfg +5000 +1 +5000 -450000 +2250000",
    "sWN LMDscandatacfg 01 00 0 0 0 00 00 0 0 0 0 +1",
    "sMN LMCstartmeas",
)


def run_sicktoolbox(port: int, *, scans: int = 50) -> list[Telegram]:
    """sicktoolbox: connect 1 s, replies 5 s, STlms polled until 7 (60 s), then subscribe."""
    sock = _connect(port, 1.0)
    reader = _Frames(sock, binary=False)
    checks: dict[str, Callable[[list[bytes]], bool]] = {
        "sMN mLMPsetscancfg": lambda t: t[2] == b"0",  # it checks the status character
    }
    try:
        for request in SICKTOOLBOX_REQUESTS:
            sock.sendall(stx(request))
            try:
                tokens = reader.answer(5.0).split(b" ")
            except TimeoutError:
                raise NotStreaming(f"no reply to {request!r} within 5 s") from None
            check = checks.get(" ".join(request.split(" ")[:2]))
            if tokens[0] == b"sFA" or (check is not None and not check(tokens)):
                raise NotStreaming(f"{request!r} answered {b' '.join(tokens)!r}")
        deadline = time.monotonic() + 60.0
        while True:
            sock.sendall(stx("sRN STlms"))
            if int(reader.answer(5.0).split(b" ")[2], 16) == 7:
                break
            if time.monotonic() > deadline:
                raise NotStreaming("STlms never 7 within 60 s")
            time.sleep(0.1)
        sock.sendall(stx("sEN LMDscandata 1"))
        if reader.answer(5.0) != b"sEA LMDscandata 1":
            raise NotStreaming("sEN LMDscandata not acknowledged")
        return _scans(reader, scans, timeout=5.0, who="sicktoolbox: no scan within 5 s")
    finally:
        sock.close()
