"""CSV files read and rewritten line by line, in bounded memory: the results and steps files of a run.

Lines are bytes with their newline; a file is a header line and rows. The last line of a file may be torn
(a kill mid-write leaves it without its newline): `is_torn` says so, and the readers here skip it. Rewrites
(`sort_csv`, `keep_rows`) go through `avp_cli.io.outputs.atomic_output`, so an interrupted rewrite leaves the
file as it was.
"""

from __future__ import annotations

import csv
import io
from array import array
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path

import numpy as np

from avp_cli.io.outputs import atomic_output


def iter_lines(path: Path) -> Iterator[tuple[int, bytes]]:
    """(byte offset, line incl. newline) of every line after the header."""
    with open(path, "rb") as f:
        pos = len(f.readline())
        for line in f:
            yield pos, line
            pos += len(line)


def numbered_lines(path: Path) -> Iterator[tuple[int, bytes, int, bool]]:
    """(byte offset, line, line number, is the last line) of every line after the header (numbered from 2)."""
    prev = None
    for number, (pos, line) in enumerate(iter_lines(path), start=2):
        if prev is not None:
            yield (*prev, False)
        prev = (pos, line, number)
    if prev is not None:
        yield (*prev, True)


def is_torn(line: bytes) -> bool:
    """A line without its newline: the end of a write cut short (only ever the last line of a file)."""
    return not line.endswith(b"\n")


def complete_lines(path: Path) -> Iterator[tuple[int, bytes, int]]:
    """(offset, line, line number) of each line after the header; a torn last line is skipped."""
    for pos, line, number, _ in numbered_lines(path):
        if not is_torn(line):
            yield pos, line, number


def read_header(path: Path) -> list[str] | None:
    """The header's fields, or None for an empty file or one whose header line is torn."""
    with open(path, "rb") as f:
        line = f.readline()
    if is_torn(line):
        return None
    return split_fields(line)


def split_fields(line: bytes) -> list[str]:
    """The fields of one CSV line (quoted fields as `csv` writes them)."""
    text = line.decode("utf-8", errors="replace").rstrip("\r\n")
    if '"' not in text:
        return text.split(",")
    return next(csv.reader([text]), [])


class RowReader:
    """Parse lines of a CSV with header `columns` into the values of `names` (in that order)."""

    def __init__(self, columns: Sequence[str], names: Sequence[str]):
        self.n = len(columns)
        self.idx = [list(columns).index(c) for c in names]

    def __call__(self, line: bytes) -> list[str] | None:
        """The values of `names`, or None when the line has the wrong number of fields."""
        f = split_fields(line)
        if len(f) != self.n:
            return None
        return [f[i] for i in self.idx]


def csv_line(values: Sequence) -> str:
    """One CSV line (with newline) as `csv.writer` writes it."""
    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerow(values)
    return buf.getvalue()


def column_diff(got: Sequence[str], want: Sequence[str]) -> str:
    """How header `got` differs from `want`, for messages ("missing a, b; extra c")."""
    missing = [c for c in want if c not in got]
    extra = [c for c in got if c not in want]
    parts = []
    if missing:
        parts.append("missing " + ", ".join(missing))
    if extra:
        parts.append("extra " + ", ".join(extra))
    return "; ".join(parts) or "same columns in another order"


def sort_csv(path: Path, keys: Sequence[tuple[str, type]]) -> int:
    """Rewrite a CSV sorted by `keys` ((column, str|int|float), most significant first), atomically.

    Memory: one (key codes, offset, length) entry per row, never the rows themselves. A torn last line is
    dropped. Returns the row count; raises ValueError for a line with a wrong number of fields."""
    header = read_header(path)
    if header is None:
        return 0
    read = RowReader(header, [k for k, _ in keys])
    cols: list[array] = [array("d") if t is float else array("q") for _, t in keys]
    codes: list[dict[str, int]] = [{} for _ in keys]
    offsets, lengths = array("q"), array("q")
    for pos, line, number in complete_lines(path):
        vals = read(line)
        if vals is None:
            raise ValueError(f"{path}: line {number} has a wrong number of fields")
        for j, ((_, kind), v) in enumerate(zip(keys, vals, strict=True)):
            cols[j].append(codes[j].setdefault(v, len(codes[j])) if kind is str else kind(v))
        offsets.append(pos)
        lengths.append(len(line))
    sort_keys = []
    for j, (_, kind) in enumerate(keys):
        a: np.ndarray = np.frombuffer(cols[j], dtype=np.float64 if kind is float else np.int64)
        if kind is str:  # first-seen codes → ranks in string order
            names = sorted(codes[j])
            rank = np.empty(len(names), dtype=np.int64)
            for r, name in enumerate(names):
                rank[codes[j][name]] = r
            a = rank[a] if len(a) else a
        sort_keys.append(a)
    order = np.lexsort(sort_keys[::-1]) if offsets else np.zeros(0, dtype=np.int64)
    off, ln = np.frombuffer(offsets, dtype=np.int64), np.frombuffer(lengths, dtype=np.int64)
    with open(path, "rb") as src, atomic_output(path) as dst:
        dst.write(src.readline())
        for i in order:
            src.seek(int(off[i]))
            dst.write(src.read(int(ln[i])))
    return len(offsets)


def keep_rows(path: Path, column: str, keep: Callable[[str], bool]) -> int:
    """Rewrite `path` atomically with only the complete rows whose `column` value passes `keep`; returns the
    rows kept (rows with a wrong number of fields and a torn last line are dropped)."""
    header = read_header(path)
    if header is None:
        return 0
    read = RowReader(header, [column])
    kept = 0
    with open(path, "rb") as src, atomic_output(path) as dst:
        dst.write(src.readline())
        for _, line, _ in complete_lines(path):
            vals = read(line)
            if vals is not None and keep(vals[0]):
                dst.write(line)
                kept += 1
    return kept
