"""numba's disk cache keyed on the content of every source a kernel compiles in.

numba keys a cached function on the (mtime, size) of the file that defines it, and nothing else. The kernels
inline their neighbours' helpers (`inline="always"`) and compile in `avp_cli.core.arrays`' constants, so after an
edit of one of those files a kernel would load a stale compiled version. `key_cache_on_sources` replaces that
stamp, for every cached kernel defined in a module of this package, by the sha256 of the module's file, of the
package's other modules and of core/arrays.py: an edit of any of them recompiles on the next use (and in `make`'s
`.venv/kernels-compiled`). It sets numba's private `_cache._cache_file._source_stamp` (numba 0.60–0.68); the
tests check that the stamp is what numba compares before loading a cached kernel.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

from numba.core.registry import CPUDispatcher


def sources(path: str | Path) -> list[Path]:
    """The files a kernel defined in `path` is compiled from: `path`, the other modules beside it (sorted by
    name) and core/arrays.py of the package above."""
    path = Path(path)
    return [
        path,
        *sorted(p for p in path.parent.glob("*.py") if p.name != path.name),
        path.parent.parent / "core" / "arrays.py",
    ]


def source_stamp(path: str | Path) -> tuple[str, ...]:
    """Content hashes (sha256) of `sources(path)`, in that order."""
    return tuple(hashlib.sha256(p.read_bytes()).hexdigest() for p in sources(path))


def key_cache_on_sources(namespace: dict, path: str | Path) -> None:
    """Stamp numba's cache index of every cached dispatcher in `namespace` (a module's globals, defined in
    `path`) with `source_stamp(path)`."""
    stamp = source_stamp(path)
    for obj in list(namespace.values()):
        if (
            isinstance(obj, CPUDispatcher)
            and getattr(obj, "_cache", None) is not None
            and getattr(obj.py_func, "__module__", None) == namespace["__name__"]
        ):
            obj._cache._cache_file._source_stamp = stamp  # type: ignore[attr-defined]  # numba's stubs omit the dispatcher's private cache
