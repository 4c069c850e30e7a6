"""The decorator of kinemimic's compiled kernels: numba's ``njit`` with an on-disk cache that cannot go stale.

numba checks a cached function against its own source file only, so a kernel that inlines or calls a function
of another module keeps its old machine code after that module changes. Every kernel module imports
:func:`njit` from here; its cache entries are stamped with a hash of every kernel module's source, so a change to
any of them recompiles all of them. The cache lives where numba keeps it (``__pycache__`` beside the module,
``$NUMBA_CACHE_DIR``, or the user's cache folder when the package folder is read-only).
"""

from __future__ import annotations

import functools
import hashlib
from pathlib import Path
from typing import Any

from numba import njit as _numba_njit
from numba import prange
from numba.core import caching

__all__ = ["kernels_stamp", "njit", "plain", "prange"]

_ROOT = Path(__file__).resolve().parent
_MARK = "from kinemimic._jit import"


@functools.cache
def kernels_stamp() -> str:
    """A hash of the sources of every kernel module (those that import this one) and of this module."""
    h = hashlib.sha256()
    for path in sorted(_ROOT.rglob("*.py")):
        text = path.read_bytes()
        if path.name == "_jit.py" and path.parent == _ROOT or _MARK.encode() in text:
            h.update(str(path.relative_to(_ROOT)).encode())
            h.update(b"\0")
            h.update(text)
    return h.hexdigest()


class _KernelStamp:
    """A numba cache locator mixin: kinemimic's functions only, stamped with :func:`kernels_stamp`."""

    def get_source_stamp(self) -> Any:
        return (super().get_source_stamp(), kernels_stamp())  # type: ignore[misc]

    @classmethod
    def from_function(cls, py_func: Any, py_file: str) -> Any:
        try:
            Path(py_file).resolve().relative_to(_ROOT)
        except ValueError:
            return None
        return super().from_function(py_func, py_file)  # type: ignore[misc]


class _UserProvided(_KernelStamp, caching.UserProvidedCacheLocator):
    pass


class _InTree(_KernelStamp, caching.InTreeCacheLocator):
    pass


class _UserWide(_KernelStamp, caching.UserWideCacheLocator):
    pass


def _register() -> None:
    classes = caching.CacheImpl._locator_classes
    for cls in reversed((_UserProvided, _InTree, _UserWide)):
        if cls not in classes:
            classes.insert(0, cls)


_register()


def njit(*args: Any, **kwargs: Any) -> Any:
    """``numba.njit``, cached on disk by default (``cache=True``) under the kernels' stamp."""
    kwargs.setdefault("cache", True)
    return _numba_njit(*args, **kwargs)


def plain(record: Any) -> Any:
    """``record`` with every NamedTuple in it turned into a plain tuple, for a kernel's arguments: numba types a
    plain tuple of arrays in microseconds at each call but a NamedTuple only through Python, field by field
    (about 0.1 ms for the pipeline's records). The kernels rebuild the named records inside, at no cost."""
    if isinstance(record, tuple):
        return tuple(plain(v) for v in record)
    return record
