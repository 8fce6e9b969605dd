"""A Linux PM QoS CPU latency request (``/dev/cpu_dma_latency``), held while the daemon runs.

While a process keeps that device open with a 32-bit value ``us`` written to it, no CPU enters an
idle state whose exit latency is above ``us`` microseconds (``0``: the CPUs poll when idle, they
never halt). Closing the file (or the process ending) drops the request. This is the kernel's
interface for latency-bound work (Documentation/power/pm_qos_interface.rst; tuned's
``latency-performance`` profile and cyclictest use it).

Why the daemon offers it: every scan wakes a chain of threads (the driver's read, the worker,
zenoh's writer, then the subscriber's reader in another process). A wake-up that lands on a CPU in
a deep idle state, or on a virtual CPU that halted, costs tens to hundreds of microseconds, and
the code then runs on cold caches. The price is power: the CPUs stay in shallow idle states (with
``0`` they spin; in a VM the host sees busy cores). It affects the whole machine, not only this
process, so it is off unless asked for.
"""

from __future__ import annotations

import os
import struct

from scanseg.errors import ConfigError

#: the PM QoS CPU latency device of Linux
DEVICE = "/dev/cpu_dma_latency"
#: largest request (µs) the kernel takes (``s32``)
MAX_US = 2**31 - 1


class CpuLatencyRequest:
    """Hold a CPU exit-latency limit of ``us`` µs (``0..MAX_US``) from :meth:`open` to
    :meth:`close` (also a context manager). ``path`` is the device (tests use a plain file)."""

    def __init__(self, us: int, path: str = DEVICE) -> None:
        if isinstance(us, bool) or not isinstance(us, int) or not 0 <= us <= MAX_US:
            raise ConfigError(f"cpu_latency_us {us!r}: use an integer 0..{MAX_US} (µs)")
        self.us = us
        self.path = path
        self._fd: int | None = None

    @property
    def held(self) -> bool:
        return self._fd is not None

    def open(self) -> CpuLatencyRequest:
        """Make the request; :class:`ConfigError` (saying what to do) when the device cannot be
        opened or written."""
        if self._fd is not None:
            return self
        try:
            fd = os.open(self.path, os.O_WRONLY)
        except FileNotFoundError:
            raise ConfigError(
                f"cpu_latency_us: {self.path} does not exist (a Linux kernel with PM QoS is "
                "needed); remove the setting"
            ) from None
        except PermissionError:
            raise ConfigError(
                f"cpu_latency_us: no write access to {self.path} (root only by default): run as "
                "root, or give the daemon's group access with a udev rule (deploy/README.md)"
            ) from None
        except OSError as exc:
            raise ConfigError(f"cpu_latency_us: {self.path}: {exc.strerror or exc}") from exc
        try:
            os.write(fd, struct.pack("<i", self.us))
        except OSError as exc:
            os.close(fd)
            why = exc.strerror or exc
            raise ConfigError(f"cpu_latency_us: writing {self.path}: {why}") from exc
        self._fd = fd
        return self

    def close(self) -> None:
        """Drop the request (idempotent)."""
        fd, self._fd = self._fd, None
        if fd is not None:
            os.close(fd)

    def __enter__(self) -> CpuLatencyRequest:
        return self.open()

    def __exit__(self, *exc: object) -> None:
        self.close()


def current_limit_us(path: str = DEVICE) -> int | None:
    """The limit in force on the machine (the smallest request; µs), None if unreadable."""
    try:
        with open(path, "rb") as f:
            raw = f.read(4)
    except OSError:
        return None
    return struct.unpack("<i", raw)[0] if len(raw) == 4 else None
