"""The live terminal view of ``scanseg demo``: a zenoh subscriber that draws each scan's points and
lines and the rates.

Three pieces, each usable alone (and :class:`TerminalScreen` for the terminal itself):

- :class:`BrailleCanvas` and :func:`render_frame`: pure rendering. A top-down plot in character
  cells, each cell a braille character of 2 x 4 dots (a terminal cell is about twice as tall as
  wide, so the dots are about square). The sensor sits in the middle, x (forward) points up, y
  (left) points left; scan points are grey dots, lines are coloured. ANSI colours only (no curses);
  ``color=False`` gives plain braille.
- :class:`ViewStats`: rates, latency and drops of the lines stream as the viewer sees it
  (:class:`ViewSnapshot` says what each is).
- :class:`LiveView`: the zenoh side. ``<prefix>/lines`` through a callback that only hands the
  bytes and the receive time to a bounded deque (every lines message counts for the rates);
  ``<prefix>/scan`` and ``<prefix>/status`` through ``RingChannel(1)`` (only the newest is drawn).
  :meth:`LiveView.poll` decodes in the caller's thread.
"""

from __future__ import annotations

import contextlib
import math
import os
import sys
import threading
import time
from collections import deque
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any, TextIO

import numpy as np

from driver.scan import beam_angles
from service import schema
from service.pipeline import percentiles_ms

# --- rendering --------------------------------------------------------------------------------

#: braille dot bit for (dx, dy) in a cell, dx 0..1 left to right, dy 0..3 top to bottom
_DOT_BITS = np.array([[0x01, 0x02, 0x04, 0x40], [0x08, 0x10, 0x20, 0x80]], dtype=np.uint8)
_BRAILLE_BASE = 0x2800

#: ANSI SGR codes: index 0 = no colour; 1 = scan points; 2 = sensor; 3.. = line palette
_POINT, _SENSOR = 1, 2
_SGR = ("", "90", "1;97", "96", "95", "92", "93", "94", "91", "36", "35", "32", "33")
_N_LINE_COLOURS = len(_SGR) - 3

#: half-widths of the view (m) the auto scale picks from
NICE_EXTENTS_M = (1.0, 1.5, 2.0, 3.0, 4.0, 5.0, 6.0, 8.0, 10.0, 12.0, 15.0, 20.0, 25.0)


class BrailleCanvas:
    """A ``cols`` x ``rows`` cell canvas of ``2 * cols`` x ``4 * rows`` dots with one colour per
    cell (the colour drawn last with the highest priority wins). Dot coordinates are floats:
    ``u`` to the right, ``v`` down, ``(0, 0)`` the top-left corner of the top-left cell."""

    def __init__(self, cols: int, rows: int) -> None:
        if cols < 1 or rows < 1:
            raise ValueError(f"canvas needs at least 1 x 1 cells, got {cols} x {rows}")
        self.cols, self.rows = cols, rows
        self.bits = np.zeros((rows, cols), dtype=np.uint8)
        self.colour = np.zeros((rows, cols), dtype=np.uint8)
        self._prio = np.zeros((rows, cols), dtype=np.uint8)
        self.overlay: dict[tuple[int, int], tuple[str, int]] = {}

    @property
    def width(self) -> int:
        """dots"""
        return 2 * self.cols

    @property
    def height(self) -> int:
        """dots"""
        return 4 * self.rows

    def dots(self, u: np.ndarray, v: np.ndarray, colour: int, priority: int = 1) -> int:
        """Set the dots at ``(u, v)`` (``(N,)`` float dot coordinates; NaN and off-canvas ones are
        skipped). Returns how many were on the canvas."""
        u = np.floor(np.asarray(u, dtype=np.float64))
        v = np.floor(np.asarray(v, dtype=np.float64))
        ok = np.isfinite(u) & np.isfinite(v) & (u >= 0) & (v >= 0)
        ok &= (u < self.width) & (v < self.height)
        iu, iv = u[ok].astype(np.intp), v[ok].astype(np.intp)
        if iu.size == 0:
            return 0
        rows, cols = iv // 4, iu // 2
        np.bitwise_or.at(self.bits, (rows, cols), _DOT_BITS[iu % 2, iv % 4])
        take = self._prio[rows, cols] <= priority
        self.colour[rows[take], cols[take]] = colour
        self._prio[rows[take], cols[take]] = priority
        return int(iu.size)

    def segment(
        self, u0: float, v0: float, u1: float, v1: float, colour: int, priority: int = 2
    ) -> int:
        """A straight segment between two dot positions, sampled every half dot."""
        if not all(math.isfinite(x) for x in (u0, v0, u1, v1)):
            return 0
        n = max(2, math.ceil(2.0 * math.hypot(u1 - u0, v1 - v0)) + 1)
        n = min(n, 8 * (self.width + self.height))  # a segment far off the canvas stays cheap
        t = np.linspace(0.0, 1.0, n)
        return self.dots(u0 + (u1 - u0) * t, v0 + (v1 - v0) * t, colour, priority)

    def text(self, col: int, row: int, char: str, colour: int) -> None:
        """Put one (single-width) character in a cell, over the dots."""
        if 0 <= col < self.cols and 0 <= row < self.rows:
            self.overlay[(row, col)] = (char, colour)

    def lines(self, color: bool = True) -> list[str]:
        """The canvas as ``rows`` strings of ``cols`` characters (plus ANSI codes if ``color``)."""
        out: list[str] = []
        chars = np.where(self.bits > 0, self.bits.astype(np.int32) + _BRAILLE_BASE, 0x20)
        for r in range(self.rows):
            parts: list[str] = []
            current = 0
            for c in range(self.cols):
                ch, col = chr(chars[r, c]), int(self.colour[r, c]) if self.bits[r, c] else 0
                over = self.overlay.get((r, c))
                if over is not None:
                    ch, col = over
                if color and col != current:
                    parts.append(f"\x1b[{_SGR[col]}m" if col else "\x1b[0m")
                    current = col
                parts.append(ch)
            if color and current:
                parts.append("\x1b[0m")
            out.append("".join(parts))
        return out


def scan_points(scan: schema.ScanMsg) -> tuple[np.ndarray, np.ndarray]:
    """``(x, y)``, each ``(N,)`` float64 m in the sensor frame (NaN where there was no echo)."""
    r = np.asarray(scan.ranges, dtype=np.float64)
    a = beam_angles(scan.angle_min, scan.angle_increment, r.size)
    return r * np.cos(a), r * np.sin(a)


def fit_extent(x: np.ndarray, y: np.ndarray, quantile: float = 0.97) -> float:
    """The smallest of :data:`NICE_EXTENTS_M` that holds ``quantile`` of the points (m)."""
    ok = np.isfinite(x) & np.isfinite(y)
    if not ok.any():
        return NICE_EXTENTS_M[-1]
    need = float(np.quantile(np.maximum(np.abs(x[ok]), np.abs(y[ok])), quantile)) * 1.05
    return next((e for e in NICE_EXTENTS_M if e >= need), NICE_EXTENTS_M[-1])


@dataclass(frozen=True)
class Projection:
    """Sensor frame (m) -> canvas dots: the sensor at ``(u0, v0)``, ``scale`` dots per metre,
    x up, y left."""

    u0: float
    v0: float
    scale: float

    @classmethod
    def fit(cls, canvas: BrailleCanvas, extent_m: float) -> Projection:
        """``extent_m`` either side of the sensor fits the shorter side of the canvas."""
        scale = min(canvas.width, canvas.height) / (2.0 * extent_m)
        return cls(canvas.width / 2.0, canvas.height / 2.0, scale)

    def __call__(self, x: Any, y: Any) -> tuple[Any, Any]:
        return self.u0 - np.asarray(y) * self.scale, self.v0 - np.asarray(x) * self.scale


def draw_scene(
    canvas: BrailleCanvas,
    extent_m: float,
    scan: schema.ScanMsg | None,
    lines: schema.LinesMsg | None,
) -> Projection:
    """Scan points (grey), lines (palette colours, by index) and the sensor (``^``, facing up)."""
    proj = Projection.fit(canvas, extent_m)
    if scan is not None:
        canvas.dots(*proj(*scan_points(scan)), _POINT, priority=1)
    if lines is not None:
        for i, line in enumerate(lines.lines):
            u0, v0 = proj(*line.start)
            u1, v1 = proj(*line.end)
            canvas.segment(
                float(u0), float(v0), float(u1), float(v1), 3 + i % _N_LINE_COLOURS, priority=2
            )
    canvas.text(int(proj.u0 // 2), int(proj.v0 // 4), "^", _SENSOR)
    return proj


def _fit_text(text: str, width: int) -> str:
    return text if len(text) <= width else text[: max(0, width - 1)] + "~"


def render_frame(
    scan: schema.ScanMsg | None,
    lines: schema.LinesMsg | None,
    *,
    cols: int,
    rows: int,
    title: str = "",
    status: str = "",
    note: str = "",
    extent_m: float | None = None,
    color: bool = True,
) -> str:
    """One whole screen for a ``cols`` x ``rows`` terminal: the title row, the plot, the status
    row and a note row; ``rows`` lines joined by ``\\r\\n`` (no trailing newline), each starting
    at the left margin, at most ``cols - 1`` visible characters (never writes the last column, so
    no terminal auto-wraps) and ending with erase-to-end-of-line. ``extent_m``: metres either side
    of the sensor (default: fitted to the scan)."""
    width = max(1, cols - 1)
    plot_rows = max(1, rows - 3)
    canvas = BrailleCanvas(width, plot_rows)
    if extent_m is None:
        extent_m = fit_extent(*scan_points(scan)) if scan is not None else 10.0
    proj = draw_scene(canvas, extent_m, scan, lines)
    metres_per_cell = 2.0 / proj.scale
    scale = f"view +-{extent_m:g} m, 1 cell = {100 * metres_per_cell:.0f} cm, x up"
    bold, dim, reset = ("\x1b[1m", "\x1b[2m", "\x1b[0m") if color else ("", "", "")
    out = [bold + _fit_text(title, width) + reset]
    out += canvas.lines(color)
    out.append(_fit_text(status, width))
    out.append(dim + _fit_text(f"{scale} | {note}" if note else scale, width) + reset)
    return "\r\n".join(line + "\x1b[K" for line in out[:rows])  # erase to the end of the line


# --- statistics --------------------------------------------------------------------------------


def _or_dash(x: float, unit: str = "") -> str:
    """``x`` with one decimal and ``unit``, or ``-`` when it is NaN (nothing measured yet)."""
    return "-" if math.isnan(x) else f"{x:.1f}{unit}"


#: the status line without a terminal, and the status row of the terminal view
_PLAIN_LINE = (
    "t={t:.1f}s scans={scans} ({rate_hz:.1f}/s) lines/scan={lps} "
    "latency p50={p50} p99={p99} drops={drops}"
)
_STATUS_ROW = (
    "scans {scans} ({rate_hz:.1f}/s) | lines/scan {lps} | "
    "latency p50 {p50} p99 {p99} | drops {drops}"
)


@dataclass(frozen=True)
class ViewSnapshot:
    """What the status line shows. ``t`` s since the view started; ``scans`` lines messages
    received in all; ``rate_hz``, ``lines_per_scan``, ``p50_ms`` / ``p99_ms`` (receive time -
    stamp) over the last window; ``drops``: scans that never reached the view (``scan_seq`` gaps)
    plus scans lost between sensor and daemon (``source_lost`` of the daemon's status)."""

    t: float
    scans: int
    rate_hz: float
    lines_per_scan: float
    p50_ms: float
    p99_ms: float
    drops: int

    def render(self, template: str, ms_unit: str) -> str:
        """``template`` filled in (``str.format`` fields ``t``, ``scans``, ``rate_hz``, ``drops``,
        and ``lps``, ``p50``, ``p99`` with one decimal, ``-`` for NaN, latencies + ``ms_unit``)."""
        return template.format(
            **vars(self),
            lps=_or_dash(self.lines_per_scan),
            p50=_or_dash(self.p50_ms, ms_unit),
            p99=_or_dash(self.p99_ms, ms_unit),
        )

    def plain(self) -> str:
        """The line printed without a terminal."""
        return self.render(_PLAIN_LINE, "ms")


class ViewStats:
    """Rates and latency of the received lines messages over the last ``window_s`` seconds of
    arrivals (host Unix time, the clock of the stamps); ``t`` of a snapshot runs on the monotonic
    clock from ``start``."""

    def __init__(self, window_s: float = 1.0, start: float | None = None) -> None:
        self.window_s = window_s
        self.start = time.monotonic() if start is None else start
        self.scans = 0
        self._gaps = schema.SeqGaps()
        self.source_lost = 0
        self._first_arrival: float | None = None
        self._window: deque[tuple[float, int, float]] = deque()  # (arrival, n lines, latency s)

    def add_lines(self, msg: schema.LinesMsg, received: float) -> None:
        """``received``: host Unix time the message arrived."""
        self.scans += 1
        if self._first_arrival is None:
            self._first_arrival = received
        self._gaps.update(msg.scan_seq)  # a lower scan_seq: the daemon restarted its counter
        self._window.append((received, len(msg.lines), received - msg.stamp))

    def add_status(self, msg: schema.StatusMsg) -> None:
        self.source_lost = int(msg.drops.get("source_lost", 0) or 0)

    @property
    def gaps(self) -> int:
        """Lines messages that never reached the view (gaps in ``scan_seq``)."""
        return self._gaps.missed

    @property
    def drops(self) -> int:
        return self.gaps + self.source_lost

    def snapshot(self, now: float | None = None, mono: float | None = None) -> ViewSnapshot:
        """``now``: host Unix time (default: now); ``mono``: monotonic time for ``t``."""
        now = time.time() if now is None else now
        mono = time.monotonic() if mono is None else mono
        while self._window and self._window[0][0] < now - self.window_s:
            self._window.popleft()
        w = self._window
        first = self._first_arrival
        span = self.window_s if first is None else min(self.window_s, max(1e-3, now - first))
        lat = percentiles_ms([x[2] for x in w])
        return ViewSnapshot(
            t=mono - self.start,
            scans=self.scans,
            rate_hz=len(w) / span,
            lines_per_scan=(sum(x[1] for x in w) / len(w)) if w else math.nan,
            p50_ms=lat["p50"],
            p99_ms=lat["p99"],
            drops=self.drops,
        )


# --- the zenoh subscriber ----------------------------------------------------------------------


class LiveView:
    """Subscribes to ``prefix``'s lines (every message, for the rates), scan and status (newest
    only) on ``session``. Call :meth:`poll` from one thread; :meth:`close` undeclares."""

    #: frames a smaller auto extent must persist before the view zooms in
    SHRINK_AFTER = 20

    def __init__(self, session: Any, prefix: str, *, window_s: float = 1.0, backlog: int = 1024):
        import zenoh

        self._extent = NICE_EXTENTS_M[0]
        self._smaller = 0
        self.prefix = schema.validate_prefix(prefix)
        self.stats = ViewStats(window_s)
        self.scan: schema.ScanMsg | None = None
        self.lines: schema.LinesMsg | None = None
        self.status: schema.StatusMsg | None = None
        self._inbox: deque[tuple[bytes, float]] = deque(maxlen=backlog)
        self._recent: deque[schema.LinesMsg] = deque(maxlen=8)
        self._lines_sub = session.declare_subscriber(
            f"{prefix}/lines", zenoh.handlers.Callback(self._on_lines)
        )
        self._scan_sub = session.declare_subscriber(f"{prefix}/scan", zenoh.handlers.RingChannel(1))
        self._status_sub = session.declare_subscriber(
            f"{prefix}/status", zenoh.handlers.RingChannel(1)
        )
        self._closed = False

    def _on_lines(self, sample: Any) -> None:  # zenoh's thread: copy and hand off, nothing else
        self._inbox.append((sample.payload.to_bytes(), time.time()))

    def _decode(self, kind: str, payload: bytes) -> Any:
        """The message, or None for a payload that is not one (it is not drawn)."""
        try:
            return schema.unpack(f"{self.prefix}/{kind}", payload)
        except schema.SchemaError:
            return None

    def poll(self) -> int:
        """Take what arrived; returns the number of lines messages taken."""
        if self._closed:
            return 0
        taken = 0
        while self._inbox:
            payload, received = self._inbox.popleft()
            msg = self._decode("lines", payload)
            if isinstance(msg, schema.LinesMsg):
                self.stats.add_lines(msg, received)
                self._recent.append(msg)
                taken += 1
        for kind, sub in (("scan", self._scan_sub), ("status", self._status_sub)):
            sample = sub.try_recv()
            if sample is None:
                continue
            msg = self._decode(kind, sample.payload.to_bytes())
            if isinstance(msg, schema.ScanMsg):
                self.scan = msg
            elif isinstance(msg, schema.StatusMsg):
                self.status = msg
                self.stats.add_status(msg)
        self.lines = self._lines_for(self.scan)
        return taken

    def _lines_for(self, scan: schema.ScanMsg | None) -> schema.LinesMsg | None:
        """The lines of ``scan`` if they arrived, else the newest lines."""
        if scan is not None:
            for msg in reversed(self._recent):
                if msg.scan_seq == scan.seq:
                    return msg
        return self._recent[-1] if self._recent else None

    def extent(self) -> float:
        """The view's half-width (m): grows at once when the points need more room, shrinks only
        after the scans fitted a smaller one for :attr:`SHRINK_AFTER` frames (no jumping)."""
        if self.scan is None:
            return self._extent
        want = fit_extent(*scan_points(self.scan))
        self._smaller = 0 if want >= self._extent else self._smaller + 1
        if self._smaller == 0 or self._smaller >= self.SHRINK_AFTER:
            self._extent, self._smaller = want, 0
        return self._extent

    def frame(self, cols: int, rows: int, *, title: str, note: str = "", color: bool = True) -> str:
        return render_frame(
            self.scan,
            self.lines,
            cols=cols,
            rows=rows,
            title=title,
            status=self.stats.snapshot().render(_STATUS_ROW, " ms"),
            note=note,
            extent_m=self.extent(),
            color=color,
        )

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        for sub in (self._lines_sub, self._scan_sub, self._status_sub):
            with contextlib.suppress(Exception):  # the session may already be closed
                sub.undeclare()


# --- the terminal ------------------------------------------------------------------------------


def use_color(stream: TextIO) -> bool:
    """Colour unless ``NO_COLOR`` is set or ``TERM`` is ``dumb``."""
    return "NO_COLOR" not in os.environ and os.environ.get("TERM", "") != "dumb"


class TerminalScreen:
    """Alternate screen, hidden cursor and no echo while inside; everything restored on exit.
    :meth:`draw` writes a frame at the top-left (cursor home, no clear: no flicker)."""

    def __init__(self, out: TextIO = sys.stdout, inp: TextIO | None = sys.stdin) -> None:
        self.out = out
        self.inp = inp
        self._saved: Any = None
        self._fd: int | None = None
        self._lock = threading.Lock()

    def __enter__(self) -> TerminalScreen:
        self._noecho()
        self.out.write("\x1b[?1049h\x1b[?25l\x1b[2J\x1b[H")
        self.out.flush()
        return self

    def __exit__(self, *exc: object) -> None:
        with self._lock:
            self.out.write("\x1b[0m\x1b[?25h\x1b[?1049l")
            self.out.flush()
        self._restore()

    def _noecho(self) -> None:
        if self.inp is None:
            return
        try:
            import termios

            fd = self.inp.fileno()
            if not os.isatty(fd):
                return
            self._saved = termios.tcgetattr(fd)
            attrs = termios.tcgetattr(fd)
            attrs[3] &= ~(termios.ECHO | termios.ICANON)  # lflags; ISIG stays: Ctrl-C works
            termios.tcsetattr(fd, termios.TCSANOW, attrs)
            self._fd = fd
        except (ImportError, OSError, ValueError, AttributeError):
            self._saved = None

    def _restore(self) -> None:
        if self._saved is None or self._fd is None:
            return
        import termios

        with contextlib.suppress(OSError):
            termios.tcsetattr(self._fd, termios.TCSANOW, self._saved)
        self._saved = None

    def size(self) -> tuple[int, int]:
        """``(cols, rows)`` now (the view follows resizes)."""
        import shutil

        s = shutil.get_terminal_size((80, 24))
        return max(20, s.columns), max(8, s.lines)

    def draw(self, frame: str) -> None:
        with self._lock:
            self.out.write("\x1b[H" + frame + "\x1b[J")
            self.out.flush()

    def key_pressed(self) -> Iterator[str]:
        """Characters typed since the last call (non-blocking; nothing without a tty)."""
        if self._fd is None:
            return
        import select

        while select.select([self._fd], [], [], 0)[0]:
            data = os.read(self._fd, 64)
            if not data:
                return
            yield from data.decode(errors="replace")
