"""Warming the scan path's CPU caches just before the next scan is due.

Between two scans the reader sleeps 20 or 40 ms. On a shared or power-saving CPU that sleep
costs the codec's code and data their place in the caches, so decoding the next telegram takes
two to three times as long as back to back. On the README's 2-vCPU VM a 1081-beam CoLa-A
telegram decodes in 0.09 ms back to back and 0.32 ms after a 40 ms sleep.

:class:`Prewarm` runs the same path on a copy of a scan telegram a little ahead of the next
one, so the real telegram finds the caches warm. The copy, made from a connection's first scan,
goes through a :class:`~driver.cola.ColaConnection` of its own and its own conversion; nothing it
makes is kept. It is cut to :data:`WARM_BEAMS` beams (:func:`warm_frame`): what the sleep costs
is the code and its fixed data, not the beams, and a short copy warms as well as a whole one for
less (1081 beams on that VM, 1 ms ahead: the real decode 0.20 ms after a whole copy, 0.19 after a
101-beam one, which itself took 0.22 ms against 0.34).

Nothing here reads a socket or a clock: the caller passes the times (perf_counter s).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace

from driver.cola import ColaConnection, Dialect, Role, Telegram, encode_telegram

#: beams per channel of the warm-up's copy (a multiple of every decimation: 1, 2, 4)
WARM_BEAMS = 100

#: a late arrival moves the expected phase this far towards it (an early one resets it)
_LATE_GAIN = 0.1

#: s, no warm-up starts later than this before the expected scan: about what a cold one takes,
#: so a thread that woke late does not hold the scan it was to warm up for
GUARD_S = 0.0003


def warm_frame(tel: Telegram, dialect: Dialect) -> bytes:
    """The LMDscandata telegram ``tel`` framed in ``dialect``, every channel cut to
    :data:`WARM_BEAMS` beams."""
    data = tel.args[0]

    def cut(chans: tuple) -> tuple:
        return tuple(replace(c, values=c.values[:WARM_BEAMS]) for c in chans)

    short = data.replace(channels16=cut(data.channels16), channels8=cut(data.channels8))
    return encode_telegram(replace(tel, args=(short, *tel.args[1:])), dialect)


class Prewarm:
    """Tracks the scan phase and says when the next warm-up is due.

    ``lead_s``: how long before the expected arrival of the next scan to warm up. ``period_s``:
    the scan period. The expected arrival is the earliest the arrivals so far allow: an early
    scan resets the phase; a late one moves it by a tenth of its delay, so one delayed scan
    does not push the warm-up past the next arrival.
    """

    def __init__(self, lead_s: float, period_s: float) -> None:
        self.lead_s = lead_s
        self.runs = 0  #: warm-ups run (cumulative over :meth:`restart`)
        #: scans that came without their warm-up: before it was due, or it would have started
        #: within :data:`GUARD_S` of the scan (cumulative)
        self.missed = 0
        self.restart(period_s)

    def restart(self, period_s: float) -> None:
        """A new connection: forget the phase and the kept telegram; ``period_s`` its period.
        Off when the lead is not below the period."""
        self.period_s = period_s
        self.off = not 0 < self.lead_s < period_s  #: no warm-ups (set on a failed one too)
        self._phase: float | None = None  # expected arrival time of the last scan
        self._frame = b""
        self._conn = ColaConnection(Role.CLIENT)
        self._warmed = True  # nothing to warm before the first scan

    def arrived(self, t: float, tel: Telegram, dialect: Dialect) -> None:
        """The scan telegram ``tel`` (in ``dialect``) arrived, read done at ``t``; the first of
        a connection gives the warm-ups' copy (:func:`warm_frame`)."""
        if not self._frame:
            self._frame = warm_frame(tel, dialect)
        if not self._warmed and not self.off:
            self.missed += 1
        if self._phase is None:
            self._phase = t
        else:
            expected = self._phase + self.period_s
            # a scan more than a period late is a gap (a lost scan, a reconnect): start again
            if t < expected or t - expected > self.period_s:
                self._phase = t
            else:
                self._phase = expected + _LATE_GAIN * (t - expected)
        self._warmed = False

    def due(self) -> float | None:
        """When to warm up next (perf_counter s), or ``None`` when there is nothing to do."""
        if self._warmed or self.off or self._phase is None or not self._frame:
            return None
        return self._phase + self.period_s - self.lead_s

    def run(self, now: float, convert: Callable[[object], object]) -> None:
        """At ``now`` (perf_counter s), decode the kept telegram and pass its first argument to
        ``convert`` (the caller's conversion to a scan); the results are dropped. Nothing is run
        within :data:`GUARD_S` of the expected scan. Errors are the caller's to ignore."""
        self._warmed = True
        if self._phase is not None and now > self._phase + self.period_s - GUARD_S:
            self.missed += 1  # too late: the scan comes without it
            return
        conn = self._conn
        conn.receive_data(self._frame)
        tel = conn.next_event()
        args = getattr(tel, "args", None)
        if args:
            convert(args[0])
        self.runs += 1
