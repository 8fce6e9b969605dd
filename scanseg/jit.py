"""How the compiled kernels (the segmenter's, the CoLa-A scan decoder's, the lines packer's) are
built: numba's ``njit`` with an on-disk cache that is invalidated by a change to any module of
the kernel's package and also works from a read-only install. A :func:`kernel` releases the GIL
while it runs; a :func:`short_kernel` keeps it (see there why).

numba checks a cached function against its own source file only, but a kernel inlines the
functions of other modules: here every function's stamp is the hash of all the sources of its
package (the directory of its module). The cache goes where numba would put it
(``NUMBA_CACHE_DIR``, the package's ``__pycache__``, the user's cache directory), else to a
private directory of this user under the temporary directory (mode 0700, used only if this
user owns it and nobody else can write it: a cache holds pickles). Failing all, the functions
are compiled without a cache.
"""

from __future__ import annotations

import functools
import hashlib
import inspect
import os
import stat
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar

from numba import njit
from numba.core import caching

F = TypeVar("F", bound=Callable[..., object])

#: the directories whose modules hold kernels (each registered by :func:`kernel`)
PACKAGES: set[Path] = set()


@functools.cache
def source_stamp(package: Path) -> bytes:
    """sha256 of the names and contents of the modules in ``package`` (a directory)."""
    h = hashlib.sha256()
    for f in sorted(package.glob("*.py")):
        h.update(f.name.encode())
        h.update(f.read_bytes())
    return h.digest()


def _writable(path: Path) -> bool:
    """Whether files can be made in ``path`` (created if missing)."""
    try:
        path.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=path):
            return True
    except OSError:
        return False


def _private_dir(path: Path) -> bool:
    """Whether ``path`` is (or could be made) a directory of this user that only they can
    write."""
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


def private_tmp(tmp: Path | None = None) -> Path:
    """This user's fallback cache directory under ``tmp`` (default: the temporary directory)."""
    uid = os.getuid() if hasattr(os, "getuid") else 0
    return (tmp or Path(tempfile.gettempdir())) / f"scanseg-numba-{uid}"


def _user_cache() -> Path:
    """numba's user-wide cache directory (``$XDG_CACHE_HOME/numba`` or ``~/.cache/numba``)."""
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "numba"


def cache_location(in_tree: Path, user: Path | None = None, tmp: Path | None = None) -> Path | None:
    """Where the cache goes: ``NUMBA_CACHE_DIR`` when set, else the first usable of ``in_tree``
    (a package's ``__pycache__``), ``user`` (numba's user-wide directory) and this user's
    :func:`private_tmp` directory under ``tmp``; None when none is. The defaults are where
    numba and Python look."""
    from numba import config

    if config.CACHE_DIR:
        return Path(config.CACHE_DIR)
    for path in (in_tree, user or _user_cache()):
        if _writable(path):
            return path
    private = private_tmp(tmp)
    return private if _private_dir(private) else None


class _PackageStamp:
    """Locator mixin: only for the functions of :data:`PACKAGES`, stamped with
    :func:`source_stamp`."""

    def get_source_stamp(self) -> bytes:
        return source_stamp(Path(self._py_file).resolve().parent)  # type: ignore[attr-defined]

    @classmethod
    def from_function(cls, py_func: Any, py_file: str) -> Any:
        if Path(py_file).resolve().parent not in PACKAGES:
            return None
        return super().from_function(py_func, py_file)  # type: ignore[misc]


class _UserProvided(_PackageStamp, caching.UserProvidedCacheLocator):
    pass


class _InTree(_PackageStamp, caching.InTreeCacheLocator):
    pass


class _UserWide(_PackageStamp, caching.UserWideCacheLocator):
    pass


class _PrivateTmp(_PackageStamp, caching.UserProvidedCacheLocator):
    """This user's private directory under the temporary directory."""

    def __init__(self, py_func: Any, py_file: str) -> None:
        self._py_file = py_file
        self._lineno = py_func.__code__.co_firstlineno
        self._cache_path = str(private_tmp() / self.get_suitable_cache_subpath(py_file))

    @classmethod
    def from_function(cls, py_func: Any, py_file: str) -> Any:
        if Path(py_file).resolve().parent not in PACKAGES or not _private_dir(private_tmp()):
            return None
        self = cls(py_func, py_file)
        try:
            self.ensure_cache_path()
        except OSError:
            return None
        return self


_LOCATORS = (_UserProvided, _InTree, _UserWide, _PrivateTmp)
if not any(c in caching.CacheImpl._locator_classes for c in _LOCATORS):
    caching.CacheImpl._locator_classes[:0] = _LOCATORS


@functools.cache
def caches(package: Path) -> bool:
    """Whether the kernels of ``package`` (a directory) are cached on disk (some location is
    usable)."""
    return cache_location(package / "__pycache__") is not None


def kernel(fn: F) -> F:
    """``@njit(cache=..., nogil=True)``: compiled on first call (or loaded from the cache when
    :func:`caches` says one is usable), the GIL released while it runs."""
    return _compiled(fn, nogil=True)


def short_kernel(fn: F) -> F:
    """:func:`kernel` that keeps the GIL while it runs, for calls of some 10 to 50 us on the
    daemon's path: a thread that gave the GIL up for so short a call would then wait to take it
    back, up to the switch interval, while another sensor's thread holds it (README,
    Performance)."""
    return _compiled(fn, nogil=False)


def _compiled(fn: F, nogil: bool) -> F:
    package = Path(inspect.getfile(fn)).resolve().parent
    PACKAGES.add(package)
    return njit(cache=caches(package), nogil=nogil)(fn)  # type: ignore[no-any-return]
