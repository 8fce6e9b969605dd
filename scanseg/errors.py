"""The root of scanseg's one exception tree; it imports nothing.

Every error the project raises on purpose derives from :class:`ScansegError` and mixes in the
stdlib type that fits, so callers can catch either (``except TimeoutError`` works for the
driver's ``ColaTimeoutError``). Each package derives its own errors from here:
:mod:`driver.errors` (CoLa, device, transport, captures), :mod:`segmenter.errors`.
"""

from __future__ import annotations


class ScansegError(Exception):
    """Root of every error scanseg raises on purpose."""


class ConfigError(ScansegError, ValueError):
    """A setting, flag or configuration file is invalid (bad usage: CLI exit status 2)."""
