"""numba's disk cache keyed on the content of every source a kernel file compiles in.

numba keys a cached function on the (mtime, size) of the file that defines it, and nothing else. A kernel
file that calls `avp_cli.kernels`' inlined helpers (or compiles in `avp_cli.arrays`' constants) would then
load a stale compiled version after an edit of those files. `key_cache_on_sources` replaces that stamp, for
every cached kernel defined in a module, by the sha256 of the module's file, kernels.py and arrays.py, so
that an edit of any of them recompiles on the next use (and in `make`'s `.venv/kernels-compiled`).
It sets numba's private `_cache._cache_file._source_stamp` (numba 0.60–0.68); the tests check that the
stamp is what numba compares before loading a cached kernel.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

from numba.core.registry import CPUDispatcher

#: The files, next to a kernel module, whose content every cached kernel's stamp includes.
SOURCES = ("kernels.py", "arrays.py")


def source_stamp(path: str | Path) -> tuple[str, ...]:
    """Content hashes (sha256) of the defining file `path` and of `SOURCES` (next to it)."""
    path = Path(path)
    files = [path] + [path.with_name(name) for name in SOURCES]
    return tuple(hashlib.sha256(p.read_bytes()).hexdigest() for p in files)


def key_cache_on_sources(namespace: dict, path: str | Path) -> None:
    """Stamp numba's cache index of every cached dispatcher in `namespace` (a module's globals, defined in
    `path`) with `source_stamp(path)`."""
    stamp = source_stamp(path)
    for obj in list(namespace.values()):
        if isinstance(obj, CPUDispatcher) and getattr(obj, "_cache", None) is not None \
                and getattr(obj.py_func, "__module__", None) == namespace["__name__"]:
            obj._cache._cache_file._source_stamp = stamp
