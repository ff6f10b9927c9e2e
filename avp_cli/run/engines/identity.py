"""What makes a worker's rows this process's rows (`identity`, `identity_problem`): the Dask engine checks every
worker against its client with them."""

from __future__ import annotations

import platform
from functools import cache

#: What a worker must share with the client for its rows to be the client's: distribution names.
NUMERIC_LIBRARIES = ("numpy", "scipy", "scikit-learn", "numba")
INSTALL_HINT = "install avp-cli[cluster] (dask[distributed]) from the same avp source there (see docs/cluster.md)"


@cache
def identity() -> dict:
    """What makes this process's rows: avp version and source hash, Python, the numeric libraries."""
    from avp_cli.io import provenance

    libs = provenance.library_versions()
    numeric = {name: _version(name) if name not in libs else libs[name] for name in NUMERIC_LIBRARIES}
    return {
        "avp": provenance.VERSION,
        "version": provenance.version_string(),
        "source": provenance.source_sha256(),
        "python": platform.python_version(),
        "libraries": numeric,
    }


def _version(name: str) -> str | None:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version(name)
    except PackageNotFoundError:
        return None


def identity_problem(worker: dict, client: dict) -> str | None:
    """How a worker's `identity` differs from the client's in what makes rows (None when it does not)."""
    if (worker["avp"], worker["source"]) != (client["avp"], client["source"]):
        return (
            f"runs avp {worker['version']} with source sha256 {worker['source'][:12]}, not avp "
            f"{client['version']} with source sha256 {client['source'][:12]} as this client"
        )
    if worker["python"] != client["python"]:
        return f"runs Python {worker['python']}, not {client['python']} as this client"
    for name in NUMERIC_LIBRARIES:
        if worker["libraries"].get(name) != client["libraries"].get(name):
            return f"has {name} {worker['libraries'].get(name)}, not {client['libraries'].get(name)} as this client"
    return None


class WorkerMismatch(Exception):
    """A task found that its worker would not make this client's rows (see `identity_problem`)."""
