"""Every file a command writes: the output policy, the lock of a run, and atomic replacement.

`check_outputs` (and `check_directory` for a directory of figures or tables) is called before any
expensive work and refuses, with `UserError` naming the path:

* an output that is not a new path or an existing regular file (a directory, a device such as /dev/null,
  a FIFO, a socket) — such a path is never replaced;
* an output that is a symbolic link, to anything (also with `--force`): an output is never written through a
  link, so the file it points to is never touched. A link among the folders above it is followed (only the
  last component of the path is refused);
* an output that is one of the command's inputs or another of its outputs (symbolic and hard links
  followed: same file, same output);
* an existing output the user did not allow to be replaced (`--force`, or `--resume` continuing it);
* an output that cannot be written: its directory is not a directory or not writable, its name is too long
  for the file system, a ``..`` follows a folder that does not exist yet (``out/missing/../x.csv``: refused,
  not resolved), or the file system has less free space than the output needs at least.

A path ending in ``/`` (or ``/.``) names a folder: `file_option` (the parser of a file option on the command
line, which sees the path as typed) refuses it.

`OutputLock` holds an exclusive `fcntl.flock` on ``.<name>.lock`` beside each output (holding the PID) while
a run lasts; a second run on the same output is refused at once, naming the holder's PID. A lock file left
by a dead process blocks nothing (the kernel releases its lock). `atomic_output` writes a temp file beside
the target and renames it over it (never through a link); the result gets the permissions of the file it
replaces, or of the umask for a new one.

Long on purpose (≈ 455 lines): the whole output policy in one place, beside `docs/guarantees.md`, which
names each rule's test.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import os
import re
import shutil
import stat
import tempfile
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from avp_cli.errors import UserError

MIN_FREE_BYTES = 1 << 20  # free space asked of a file system whatever the outputs' estimated size
LOCK_WAIT_S = 0.25  # how long a lock that is just being taken or probed is retried before refusing
_LOCK_CONTENT = re.compile(rb"\d*\n?")


@dataclass(frozen=True)
class Output:
    """A file a command writes."""

    path: Path
    noun: str  # what it is, for messages: "the results file", "the run's resolved config"
    option: str | None = None  # the option that names it ("--out"); None for files written beside another
    replace: bool = False  # an existing file may be replaced (--force) or continued (--resume)
    exists_hint: str = "add --force to overwrite it"
    kind: str = "file"  # "give a {kind} name" when the path is a directory
    size: int = 0  # bytes it needs at least (free-space check)

    @property
    def label(self) -> str:
        return f"{self.option} {self.path}" if self.option else f"{self.noun} {self.path}"


@dataclass(frozen=True)
class Input:
    """A file a command reads: never to be written."""

    path: Path
    noun: str  # "the config", "the likelihood file"


def sidecar_paths(out: Path) -> tuple[Path, Path]:
    """(`<name>.config.yaml`, `<name>.provenance.json`) beside a results file.

    Named after the full file name, not the stem: `a.csv` and `a.tsv` in one directory have their own, and a
    config named `a.config.yaml` is never taken for the resolved config of `a.csv`."""
    out = Path(out)
    return out.with_name(f"{out.name}.config.yaml"), out.with_name(f"{out.name}.provenance.json")


# ------------------------------------------------------------------------------------------------ the policy


def check_outputs(outputs: Sequence[Output], inputs: Sequence[Input] = ()) -> None:
    """Refuse (`UserError`) outputs that are special files, inputs, each other, existing without leave, or
    unwritable (see the module docstring). Reads the file system only."""
    for o in outputs:
        _check_kind(o)
    _check_distinct(outputs, inputs)
    for o in outputs:
        if _exists(o.path) and not o.replace:
            what = "" if o.option else f" ({o.noun})"
            raise UserError(f"{o.path} already exists{what}; {o.exists_hint}")
    _check_writable(outputs)


def check_directory(
    path: Path, option: str, names: Sequence[str], inputs: Sequence[Input] = (), replace: bool = True
) -> None:
    """Refuse an output directory that is an existing non-directory or cannot be created, or whose files
    `names` (the ones the command writes into it) would be special files, inputs or unwritable."""
    path = Path(path)
    if _exists(path) and not path.is_dir():
        raise UserError(f"{option} {path} is a file; give a directory (it is created if missing)")
    if path.is_dir():
        if not os.access(path, os.W_OK | os.X_OK) or _read_only(path):
            raise UserError(f"{option} {path}: cannot create files in it (permission denied or read-only)")
    else:
        _creatable(path, f"{option} {path}")
    hint = f"add --force to overwrite it, or give another {option}"
    noun = f"the file written into {option}"
    check_outputs([Output(path / n, noun, replace=replace, exists_hint=hint) for n in names], inputs)


def _exists(path: Path) -> bool:
    return os.path.lexists(path)


def _special(mode: int) -> str | None:
    for test, name in (
        (stat.S_ISCHR, "character device"),
        (stat.S_ISBLK, "block device"),
        (stat.S_ISFIFO, "FIFO"),
        (stat.S_ISSOCK, "socket"),
    ):
        if test(mode):
            return name
    return None


def _check_kind(o: Output) -> None:
    if os.path.islink(o.path):
        target = os.readlink(o.path)
        if not os.path.exists(o.path):
            raise UserError(f"{o.label} is a symbolic link to {target}, which does not exist; give a file name")
        raise UserError(
            f"{o.label} is a symbolic link to {target}; outputs are never written through a link "
            "(remove the link or give another file name)"
        )
    try:
        st = os.stat(o.path)
    except FileNotFoundError:
        return
    except NotADirectoryError:
        return  # reported by _check_writable, naming the component that is not a directory
    except OSError as exc:
        if exc.errno == errno.ENAMETOOLONG:
            return  # reported by _check_writable, with the limit
        raise UserError(f"{o.label}: cannot access it ({exc.strerror})") from None
    if stat.S_ISDIR(st.st_mode):
        raise UserError(f"{o.label} is a directory; give a {o.kind} name")
    special = _special(st.st_mode)
    if special is not None:
        raise UserError(f"{o.label} is a {special}, not a regular file; give a {o.kind} name")


def _identity(path: Path) -> tuple:
    """The file a path names: (device, inode) when it exists (links followed), else its resolved path."""
    try:
        st = os.stat(path)
        return ("inode", st.st_dev, st.st_ino)
    except OSError:
        return ("path", os.path.realpath(path))


def _check_distinct(outputs: Sequence[Output], inputs: Sequence[Input]) -> None:
    ins = [(_identity(i.path), i) for i in inputs]
    seen: dict[tuple, Output] = {}
    for o in outputs:
        ident = _identity(o.path)
        for other, i in ins:
            if other == ident:
                raise UserError(f"{o.label} is {i.noun} {i.path}, an input of this command; give another file name")
        if ident in seen:
            named, clash = (o, seen[ident]) if o.option or not seen[ident].option else (seen[ident], o)
            raise UserError(f"{named.label} is {clash.noun}; give another file name")
        seen[ident] = o


def _nearest_directory(path: Path) -> tuple[Path, list[str]]:
    """(the nearest existing ancestor of the file `path` names, the names below it that will be created).

    Paths are kept as given, so that messages show them as typed."""
    path = Path(path)
    missing = [path.name]
    anc = path.parent
    while not _exists(anc) and anc != anc.parent:
        missing.insert(0, anc.name)
        anc = anc.parent
    return anc, missing


def _check_writable(outputs: Sequence[Output]) -> None:
    need: dict[int, list] = {}  # st_dev -> [bytes, directory, first output]
    for o in outputs:
        if _exists(o.path) and not os.access(o.path, os.W_OK):
            raise UserError(f"{o.label}: the file is not writable (permission denied)")
        anc = _creatable(o.path, o.label)
        entry = need.setdefault(os.stat(anc).st_dev, [MIN_FREE_BYTES, anc, o])
        entry[0] += o.size
    for total, anc, o in need.values():
        free = shutil.disk_usage(anc).free
        if free < total:
            raise UserError(
                f"{o.label}: only {free:,} bytes free on the file system of {os.path.abspath(anc)}; "
                f"writing needs at least {total:,} bytes"
            )


def _creatable(path: Path, label: str) -> Path:
    """Refuse a path whose missing parts cannot be created; return its nearest existing directory."""
    anc, missing = _nearest_directory(path)
    if not anc.is_dir():
        raise UserError(f"{label}: {anc} is not a directory")
    if ".." in missing:
        first = anc / missing[0]
        raise UserError(
            f"{label}: {first} does not exist, so the .. after it cannot be followed (create {first} "
            "first, or give the path without ..)"
        )
    if _read_only(anc):
        raise UserError(f"{label}: {anc} is on a read-only file system")
    if not os.access(anc, os.W_OK | os.X_OK):
        raise UserError(f"{label}: cannot create files in {anc} (permission denied)")
    name_max = _pathconf(anc, "PC_NAME_MAX", 255)
    for name in missing:
        n = len(os.fsencode(name))
        if n > name_max:
            raise UserError(
                f"{label}: the name {name[:40]}… is too long ({n} bytes; this file system allows {name_max})"
            )
    path_max = _pathconf(anc, "PC_PATH_MAX", 4096)
    if len(os.fsencode(os.path.abspath(path))) >= path_max:
        raise UserError(f"{label}: the path is too long (this system allows {path_max - 1} bytes)")
    return anc


def _read_only(directory: Path) -> bool:
    try:
        return bool(os.statvfs(directory).f_flag & os.ST_RDONLY)
    except (OSError, AttributeError):
        return False


def _pathconf(directory: Path, name: str, default: int) -> int:
    try:
        value = os.pathconf(directory, name)
    except (OSError, ValueError):
        return default
    return value if value > 0 else default


def file_option(text: str) -> Path:
    """The parser of a file option (``--out FILE``, ``--steps FILE``): the path as typed, refused (as a bad
    parameter, exit 2) when it ends with ``/`` or ``/.``, which name a folder — `Path` would drop them."""
    for end in ("/", "/."):
        if text.endswith(end) and text.removesuffix(end):
            import typer

            raise typer.BadParameter(
                f"{text} ends with {end}, which names a folder; give a file name, e.g. "
                f"{text.removesuffix(end).rstrip('/')}/results.csv"
            )
    return Path(text)


# ------------------------------------------------------------------------------------------------ the lock


def lock_path(path: Path) -> Path:
    """``.<name>.lock`` beside the file `path` names (through symbolic links: one lock per file)."""
    target = Path(os.path.realpath(path))
    return target.with_name(f".{target.name}.lock")


class OutputLock:
    """Exclusive locks on outputs for the lifetime of a run (a context manager; see the module docstring).

    `paths`: (output path, the option that names it) pairs; None paths are skipped."""

    def __init__(self, paths: Sequence[tuple[Path | None, str]]):
        by_lock = {lock_path(p): (Path(p), opt) for p, opt in paths if p is not None}
        self.targets = sorted(by_lock.items())
        self.fds: list[tuple[Path, int]] = []
        self.made: list[Path] = []  # folders the lock created, removed again on release while still empty

    def __enter__(self) -> OutputLock:
        try:
            for lp, (path, option) in self.targets:
                try:
                    missing = [d for d in (lp.parent, *lp.parent.parents) if not d.exists()]
                    lp.parent.mkdir(parents=True, exist_ok=True)
                    self.made += missing
                except OSError as exc:
                    raise UserError(f"{option} {path}: cannot create {lp.parent} ({exc.strerror})") from None
                self.fds.append((lp, _acquire(lp, path, option)))
        except BaseException:
            self.release()
            raise
        return self

    def __exit__(self, *exc) -> None:
        self.release()

    def release(self) -> None:
        while self.fds:
            lp, fd = self.fds.pop()
            try:
                st = os.fstat(fd)
                cur = os.stat(lp, follow_symlinks=False)
                if (cur.st_dev, cur.st_ino) == (st.st_dev, st.st_ino):
                    os.unlink(lp)  # while still locked: a waiting opener sees the inode change and retries
            except OSError:
                pass
            finally:
                os.close(fd)
        for folder in sorted(self.made, key=lambda d: len(d.parts), reverse=True):  # deepest first
            with contextlib.suppress(OSError):  # still holding something: kept
                folder.rmdir()  # a run that wrote nothing leaves no empty folder behind
        self.made.clear()


def check_unlocked(paths: Sequence[tuple[Path | None, str]]) -> None:
    """Refuse at once if another process holds the lock of one of `paths` (takes nothing, writes nothing)."""
    for p, option in paths:
        if p is None:
            continue
        lp = lock_path(p)
        try:
            fd = os.open(lp, os.O_RDONLY | os.O_NOFOLLOW | os.O_CLOEXEC)
        except OSError:
            continue  # no lock file (or an odd one, refused when the lock is taken)
        try:
            if not _try_lock(fd, fcntl.LOCK_SH):
                raise _in_use(Path(p), option, _read_pid(fd))
            fcntl.flock(fd, fcntl.LOCK_UN)
        finally:
            os.close(fd)


def _try_lock(fd: int, kind: int) -> bool:
    """Take `kind` on fd without blocking, retrying briefly (a holder may be between lock and PID write,
    or another process probing); False if it stays held."""
    deadline = time.monotonic() + LOCK_WAIT_S
    while True:
        try:
            fcntl.flock(fd, kind | fcntl.LOCK_NB)
            return True
        except BlockingIOError:
            if time.monotonic() > deadline:
                return False
            time.sleep(0.02)


def _read_pid(fd: int) -> str:
    data = os.pread(fd, 64, 0).strip()
    return data.decode() if data.isdigit() else "unknown"


def _in_use(path: Path, option: str, pid: str) -> UserError:
    return UserError(
        f"{path} is in use by another avp run (PID {pid}); wait for it to finish, or give another {option}"
    )


def _acquire(lp: Path, path: Path, option: str) -> int:
    while True:
        try:
            fd = os.open(lp, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW | os.O_CLOEXEC, 0o666)
        except OSError as exc:
            what = "is a symbolic link" if exc.errno == errno.ELOOP else f"cannot be opened ({exc.strerror})"
            raise UserError(f"the lock file {lp} of {option} {path} {what}; remove it") from None
        try:
            st = os.fstat(fd)
            if not stat.S_ISREG(st.st_mode):
                raise UserError(f"the lock file {lp} of {option} {path} is not a regular file; remove it")
            if not _try_lock(fd, fcntl.LOCK_EX):
                raise _in_use(path, option, _read_pid(fd))
            try:
                cur = os.stat(lp, follow_symlinks=False)
                same = (cur.st_dev, cur.st_ino) == (st.st_dev, st.st_ino)
            except FileNotFoundError:
                same = False
            if not same:  # released and removed by its holder between our open and our lock: take the new one
                os.close(fd)
                continue
            if not _LOCK_CONTENT.fullmatch(os.pread(fd, 64, 0)):
                raise UserError(f"{lp} exists and is not an avp lock file; remove it or give another {option}")
            os.ftruncate(fd, 0)
            os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
            return fd
        except BaseException:
            with contextlib.suppress(OSError):
                os.close(fd)
            raise


# ------------------------------------------------------------------------------------------------ writing


def umask() -> int:
    """The process umask (read without changing it where /proc allows)."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


@contextlib.contextmanager
def atomic_output(path: Path, mode: str = "wb") -> Iterator:
    """A temp file beside `path`, renamed over it when the block ends without error and removed otherwise.
    Text modes write UTF-8 with "\\n" newlines. The file gets the replaced file's permission bits, or
    ``0o666 & ~umask`` for a new file (not mkstemp's 0o600). A `path` that is a symbolic link raises OSError
    (ELOOP) before anything is written: its target is never written (the output policy refuses links first)."""
    path = Path(path)
    if os.path.islink(path):
        raise OSError(
            errno.ELOOP,
            f"it is a symbolic link to {os.readlink(path)} (outputs are never written through a link)",
            str(path),
        )
    path.parent.mkdir(parents=True, exist_ok=True)
    try:
        perms = stat.S_IMODE(os.stat(path).st_mode)
    except FileNotFoundError:
        perms = 0o666 & ~umask()
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name[:100]}.", suffix=".tmp", dir=path.parent)
    try:
        os.fchmod(fd, perms)
        text: dict[str, Any] = {} if "b" in mode else {"encoding": "utf-8", "newline": ""}
        with os.fdopen(fd, mode, **text) as f:
            yield f
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)  # replaces the directory entry: a link made meanwhile is replaced, not its target
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def write_atomic(path: Path, data: str | bytes) -> None:
    """Replace `path` by `data` atomically (see `atomic_output`)."""
    with atomic_output(path, "wb" if isinstance(data, bytes) else "w") as f:
        f.write(data)
