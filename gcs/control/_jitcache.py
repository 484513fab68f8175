"""Keeps numba's disk cache honest across modules.

numba checks only the file a cached function is defined in: a compiled kernel that
takes a constant or inlines a function from another module runs the old one from the
cache after that module is edited (a guard edit in gcs.control._kernel once left gcs sim
on the old guard). So each kernel module keeps a stamp of the files it depends on beside
its cache and empties its own cache when the stamp differs.
"""

from __future__ import annotations

import hashlib
import importlib
import sys
from pathlib import Path


def stamp(modules: tuple[str, ...]) -> str:
    """sha256 over the source of the named modules."""
    files = (Path(str(importlib.import_module(m).__file__)) for m in modules)
    return hashlib.sha256(b"".join(f.read_bytes() for f in files)).hexdigest()


def drop_stale_cache(module: str, depends_on: tuple[str, ...]) -> bool:
    """Empty the disk cache of every numba function defined in `module` when a module it
    depends on changed since the cache was written; True when it did. Called at the end of
    the kernel module, before any of its functions is first called."""
    from numba.core.registry import CPUDispatcher

    mod = sys.modules[module]
    funcs = [f for f in vars(mod).values() if isinstance(f, CPUDispatcher) and f.py_func.__module__ == module]
    want = stamp(depends_on)
    try:                                   # numba's private cache API: untyped, and guarded below
        cache_dir = Path(funcs[0]._cache._cache_path)  # type: ignore[attr-defined]
        mark = cache_dir / f"{module.rsplit('.', 1)[-1]}.deps"
        if mark.exists() and mark.read_text() == want:
            return False
        for f in funcs:
            f._cache.flush()  # type: ignore[attr-defined]
        mark.write_text(want)
        return True
    except (AttributeError, IndexError, OSError):   # another numba's internals, a read-only cache: left as it is
        return False
