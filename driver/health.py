"""The device-status bytes every LMDscandata carries: decoded, counted, and logged when they change.

SICK documents the status as a 16-bit word (LMS500 operating instructions): ``0x0000`` ok,
``0x0001`` error, ``0x0002`` contamination warning (the front screen needs cleaning),
``0x0004`` contamination error. It travels as two bytes, low byte first: a real LMS111 sends
``01 00`` (the error bit) in its first 7 scans after the start of measurement, then ``00 00``
(cola-lms1xx.md, "Device status"). So the error bit in the first :data:`STARTUP_SCANS` scans of a
connection is start-up, not a fault.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

log = logging.getLogger("driver.lms100")

ERROR = 0x0001
CONTAMINATION_WARNING = 0x0002
CONTAMINATION_ERROR = 0x0004
#: flag bit -> name, in the order names are listed
FLAG_NAMES: tuple[tuple[int, str], ...] = (
    (ERROR, "error"),
    (CONTAMINATION_WARNING, "contamination_warning"),
    (CONTAMINATION_ERROR, "contamination_error"),
)
_KNOWN = ERROR | CONTAMINATION_WARNING | CONTAMINATION_ERROR
#: scans of a connection in which the error bit counts as start-up (real LMS111: 7)
STARTUP_SCANS = 50


def status_word(status: tuple[int, int]) -> int:
    """The 16-bit status word of the two bytes as sent (low byte first)."""
    return (status[0] & 0xFF) | (status[1] & 0xFF) << 8


def status_flags(status: tuple[int, int]) -> tuple[str, ...]:
    """The names of the bits set in ``status``; undocumented bits as ``bit<n>`` (() = ok)."""
    word = status_word(status)
    names = [name for bit, name in FLAG_NAMES if word & bit]
    rest = word & ~_KNOWN
    names += [f"bit{n}" for n in range(16) if rest >> n & 1]
    return tuple(names)


def health_of(flags: tuple[str, ...], *, startup: bool = False) -> str:
    """``ok`` / ``warning`` / ``error`` of a scan's flags (the error bit alone during start-up
    is ``ok``; undocumented bits alone are a ``warning``)."""
    if not flags or (startup and flags == ("error",)):
        return "ok"
    if "contamination_error" in flags or ("error" in flags and not startup):
        return "error"
    return "warning"


@dataclass(frozen=True)
class HealthSnapshot:
    """The last scan's status bytes, flags and health, and scans counted per flag.

    ``error_scans`` leaves out the start-up scans of each connection (see the module docstring).
    """

    status: tuple[int, int] = (0, 0)
    flags: tuple[str, ...] = ()
    health: str = "unknown"
    error_scans: int = 0
    contamination_warning_scans: int = 0
    contamination_error_scans: int = 0


class DeviceHealth:
    """Follows the status bytes scan by scan (cheap while they stay the same and zero).

    :meth:`update` per scan with the bytes and the scan's number in its connection (0-based);
    a fault is logged as a warning when it appears, and as info when it clears.
    """

    def __init__(self) -> None:
        self._status: tuple[int, int] | None = None
        self._flags: tuple[str, ...] = ()
        self._health = "unknown"
        self._startup = False
        self._counts = {"error": 0, "contamination_warning": 0, "contamination_error": 0}

    def update(self, status: tuple[int, int], scan_in_connection: int) -> None:
        startup = scan_in_connection < STARTUP_SCANS
        if status != self._status or startup != self._startup:
            self._change(status, startup)
        for name in self._flags:  # () while the status is ok: nothing to count
            if name in self._counts and not (startup and name == "error"):
                self._counts[name] += 1

    def snapshot(self) -> HealthSnapshot:
        c = self._counts
        return HealthSnapshot(
            status=self._status or (0, 0),
            flags=self._flags,
            health=self._health,
            error_scans=c["error"],
            contamination_warning_scans=c["contamination_warning"],
            contamination_error_scans=c["contamination_error"],
        )

    def _change(self, status: tuple[int, int], startup: bool) -> None:
        before, flags = self._flags, status_flags(status)
        health = health_of(flags, startup=startup)
        self._status, self._flags, self._startup = status, flags, startup
        raw = f"{status[0]:02X} {status[1]:02X}"
        if health != "ok" and (health != self._health or flags != before):
            log.warning(
                "the device reports %s (status %s)%s",
                ", ".join(flags),
                raw,
                _ADVICE if any(f.startswith("contamination") for f in flags) else "",
            )
        elif health == "ok" and flags:
            log.debug("device status %s during start-up", raw)
        elif health == "ok" and self._health in ("warning", "error"):
            log.info("device status ok again")
        self._health = health


_ADVICE = ": clean the front screen (measurements may be unreliable)"
