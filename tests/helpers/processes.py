"""The live processes of this machine, from /proc (for tests of orphaned and killed workers)."""

from __future__ import annotations

from pathlib import Path


def live_processes() -> dict[int, tuple[int, str]]:
    """{pid: (parent pid, start time in clock ticks)} of every process that is not a zombie."""
    out = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if fields[0] != "Z":
                out[int(entry.name)] = (int(fields[1]), fields[19])
    return out


def children(pid: int) -> dict[int, str]:
    """{pid: start time} of the live processes whose parent is `pid`."""
    return {p: start for p, (parent, start) in live_processes().items() if parent == pid}


def descendants(pid: int) -> set[int]:
    """The live processes descending from `pid`."""
    parent = {p: pp for p, (pp, _) in live_processes().items()}
    out, frontier = set(), {pid}
    while frontier:
        frontier = {p for p, pp in parent.items() if pp in frontier} - out
        out |= frontier
    return out
