"""How the kernel pieces are compiled: numba's ``njit`` with ``nogil`` and an on-disk cache that
also works from a read-only install.

numba caches next to the source (``__pycache__``), else in the user's cache directory. When
neither can be written (a read-only package under a user without a home) and
``NUMBA_CACHE_DIR`` is unset, the cache goes to a private directory of this user under the
temporary directory (created mode 0700 and used only if this user owns it and nobody else can
write it: a cache holds pickles). Failing that, the functions are compiled without a cache.
"""

from __future__ import annotations

import os
import stat
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import TypeVar

import numba
from numba import njit

F = TypeVar("F", bound=Callable[..., object])


def _writable(path: Path) -> bool:
    """Whether files can be made in ``path`` (created if missing)."""
    try:
        path.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=path):
            return True
    except OSError:
        return False


def _private_dir(path: Path) -> bool:
    """Whether ``path`` exists or could be made as a directory of this user only."""
    try:
        path.mkdir(mode=0o700, exist_ok=True)
        st = path.lstat()
    except OSError:
        return False
    uid = os.getuid() if hasattr(os, "getuid") else st.st_uid
    return (
        stat.S_ISDIR(st.st_mode)
        and st.st_uid == uid
        and not st.st_mode & (stat.S_IWGRP | stat.S_IWOTH)
        and _writable(path)
    )


def _user_cache() -> Path:
    """numba's user-wide cache directory (``$XDG_CACHE_HOME/numba`` or ``~/.cache/numba``)."""
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "numba"


def cache_dir(
    package: Path | None = None, user: Path | None = None, tmp: Path | None = None
) -> str | None:
    """The cache directory to give numba: None when numba's own choice works (or
    ``NUMBA_CACHE_DIR`` is set), ``""`` when no directory can be used. ``package`` (the
    in-tree ``__pycache__``), ``user`` (numba's user-wide directory) and ``tmp`` (the
    temporary directory) default to where numba and Python look."""
    if numba.config.CACHE_DIR:
        return None
    package = package or Path(__file__).parent / "__pycache__"
    if _writable(package) or _writable(user or _user_cache()):
        return None
    uid = os.getuid() if hasattr(os, "getuid") else 0
    private = (tmp or Path(tempfile.gettempdir())) / f"scanseg-numba-{uid}"
    return str(private) if _private_dir(private) else ""


def _use_cache() -> bool:
    d = cache_dir()
    if d:
        numba.config.CACHE_DIR = d
    return d != ""


CACHE = _use_cache()


def kernel(fn: F) -> F:
    """``@njit(cache=CACHE, nogil=True)``: compiled on first call (or loaded from the cache),
    the GIL released while it runs."""
    return njit(cache=CACHE, nogil=True)(fn)  # type: ignore[no-any-return]
