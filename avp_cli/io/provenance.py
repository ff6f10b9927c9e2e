"""What made an output: the avp version and source, the git commit, Python, the libraries, the command line.

`environment()` is the part of a provenance record that does not depend on the run; `versions()` the short
form stored in a likelihood file; `version_string()` the string `avp --version` prints.
"""

from __future__ import annotations

import hashlib
import platform
import subprocess
import sys
from datetime import UTC, datetime
from functools import cache
from pathlib import Path

#: The libraries whose versions a provenance record lists (distribution names).
LIBRARIES = ("numpy", "scipy", "scikit-learn", "pandas", "pydantic", "typer", "tqdm", "pyyaml", "matplotlib")

_SOURCE = Path(__file__).resolve().parents[1]  # the avp_cli package
#: the package's version (`avp_cli.__version__`; pyproject.toml states it too)
VERSION = "0.1.0"


def file_sha256(path: Path) -> str:
    """sha256 hex digest of a file's bytes (read in 1 MiB chunks)."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def git_commit() -> tuple[str | None, bool | None]:
    """(HEAD commit, whether tracked files differ from it) of the checkout avp runs from; (None, None)
    outside a git checkout or without git."""
    try:
        head = subprocess.run(
            ["git", "-C", str(_SOURCE), "rev-parse", "HEAD"], capture_output=True, text=True, timeout=5, check=True
        ).stdout.strip()
        status = subprocess.run(
            ["git", "--no-optional-locks", "-C", str(_SOURCE), "status", "--porcelain", "--untracked-files=no"],
            capture_output=True,
            text=True,
            timeout=5,
            check=True,
        ).stdout
    except (OSError, subprocess.SubprocessError):
        return None, None
    return head or None, bool(status.strip())


def source_sha256() -> str:
    """sha256 of the avp_cli source files (relative path + content, in path order): whether two outputs
    were made by the same code, with or without git."""
    h = hashlib.sha256()
    for path in sorted(_SOURCE.rglob("*.py")):
        h.update(path.relative_to(_SOURCE).as_posix().encode() + b"\0" + path.read_bytes() + b"\0")
    return h.hexdigest()


@cache
def library_versions() -> dict[str, str | None]:
    """Installed version of each of `LIBRARIES` (None when missing)."""
    from importlib.metadata import PackageNotFoundError, version

    out: dict[str, str | None] = {}
    for name in LIBRARIES:
        try:
            out[name] = version(name)
        except PackageNotFoundError:
            out[name] = None
    return out


def versions() -> dict[str, str | None]:
    """avp, Python and library versions: {"avp_cli": …, "python": …, "numpy": …, …}."""
    return {"avp_cli": VERSION, "python": platform.python_version(), **library_versions()}


def version_string(commit: str | None = None, dirty: bool | None = None) -> str:
    """The package version, with the git commit when run from a checkout: "0.1.0 (git 1a2b3c4d5e6f, dirty)".

    `commit`, `dirty`: those of `git_commit()` when already known (looked up otherwise)."""
    if commit is None:
        commit, dirty = git_commit()
    if commit is None:
        return VERSION
    return f"{VERSION} (git {commit[:12]}{', dirty' if dirty else ''})"


def environment() -> dict:
    """The run-independent fields of a provenance record."""
    commit, dirty = git_commit()
    return {
        "avp_version": VERSION,
        "version": version_string(commit, dirty),
        "git_commit": commit,
        "git_dirty": dirty,
        "source_sha256": source_sha256(),
        "python": platform.python_version(),
        "platform": platform.platform(),
        "libraries": library_versions(),
        "command": [Path(sys.argv[0]).name, *sys.argv[1:]] if sys.argv else [],
    }


def now() -> str:
    """The current UTC time, ISO 8601 to the second."""
    return datetime.now(UTC).isoformat(timespec="seconds")
