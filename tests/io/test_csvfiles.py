"""`avp_cli.io.csvfiles`: line iteration with torn-line detection, bounded-memory sort and row filtering."""

from __future__ import annotations

import csv
import io
import random

import pytest
from helpers.tiny_run import listing

from avp_cli.io.csvfiles import (
    RowReader,
    column_diff,
    complete_lines,
    csv_line,
    is_torn,
    keep_rows,
    numbered_lines,
    read_header,
    sort_csv,
    split_fields,
)


def test_sort_csv_streams_quoted_fields(tmp_path):
    path = tmp_path / "x.csv"
    lines = ["k,n,v\n", 'b,2,"x,1"\n', 'a,10,"{""a"": 1}"\n', "a,2,plain\n"]
    path.write_text("".join(lines) + 'b,1,"y,2"\n')
    assert sort_csv(path, (("k", str), ("n", int))) == 4
    assert path.read_text() == 'k,n,v\na,2,plain\na,10,"{""a"": 1}"\nb,1,"y,2"\nb,2,"x,1"\n'
    assert listing(tmp_path) == {"x.csv"}  # the temp file was moved, not left behind


def test_sort_csv_matches_a_sort_of_the_parsed_rows(tmp_path):
    """Against an independent reference: csv.reader + sorted() on typed keys, ties kept in file order."""
    rng = random.Random(7)
    body = [
        [rng.choice("abc"), str(rng.randint(-5, 5)), repr(rng.choice([0.5, 1e-3, 2.0, 17.5])), f"r{i}"]
        for i in range(300)
    ]
    path = tmp_path / "x.csv"
    path.write_text(csv_line(["s", "i", "f", "id"]) + "".join(csv_line(r) for r in body))
    assert sort_csv(path, (("s", str), ("f", float), ("i", int))) == 300
    want = sorted(body, key=lambda r: (r[0], float(r[2]), int(r[1])))
    assert list(csv.reader(io.StringIO(path.read_text())))[1:] == want


def test_sort_csv_drops_a_torn_last_line_and_refuses_a_bad_one(tmp_path):
    path = tmp_path / "x.csv"
    path.write_text("k,n\nb,2\na,1\nc,")
    assert sort_csv(path, (("k", str),)) == 2 and path.read_text() == "k,n\na,1\nb,2\n"
    path.write_text("k,n\nb,2\na\nc,3\n")
    with pytest.raises(ValueError, match="x.csv: line 3 has a wrong number of fields"):
        sort_csv(path, (("k", str),))
    assert path.read_text() == "k,n\nb,2\na\nc,3\n"


def test_lines_offsets_numbers_and_torn_last_line(tmp_path):
    path = tmp_path / "x.csv"
    data = b'h1,h2\n1,"a,b"\n2,x\n3,y'
    path.write_bytes(data)
    got = list(numbered_lines(path))
    assert [(n, last) for _, _, n, last in got] == [(2, False), (3, False), (4, True)]
    for pos, line, _, _ in got:
        assert data[pos : pos + len(line)] == line
    assert [is_torn(line) for _, line, _, _ in got] == [False, False, True]
    assert [n for _, _, n in complete_lines(path)] == [2, 3]
    assert read_header(path) == ["h1", "h2"]
    path.write_bytes(b"h1,h")  # a header cut short: no columns yet
    assert read_header(path) is None and list(numbered_lines(path)) == []


def test_fields_and_row_reader():
    assert split_fields(b'a,"b,""c""",d\n') == ["a", 'b,"c"', "d"]
    read = RowReader(["x", "y", "z"], ["z", "x"])
    assert read(b"1,2,3\n") == ["3", "1"] and read(b"1,2\n") is None
    assert column_diff(["a", "c"], ["a", "b"]) == "missing b; extra c"
    assert column_diff(["b", "a"], ["a", "b"]) == "same columns in another order"


def test_keep_rows_keeps_complete_matching_rows(tmp_path):
    path = tmp_path / "x.csv"
    path.write_text("trial,v\n0,a\n1,b\n2,c\n1,d\n3,")
    assert keep_rows(path, "trial", lambda v: v in {"1", "3"}) == 2
    assert path.read_text() == "trial,v\n1,b\n1,d\n"
    assert listing(tmp_path) == {"x.csv"}
